#include "stages.h"

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "commit.h"
#include "rold/ingest/robomimic.h"
#include "rold/shards/record.h"

namespace rold::ingest {
namespace {

// The state the three stages share, under one mutex.
class Stages {
 public:
  Stages(const IngestPlan& plan, const StageOptions& opt)
      : plan_(plan), cap_(std::max<size_t>(1, opt.queue_episodes)) {}

  // Reader: every unit's records or demos as jobs, then a kUnitEnd job per unit.
  void read(const std::vector<size_t>& units) {
    std::unique_ptr<RobomimicFile> robo;
    std::string robo_path;
    for (size_t ui : units) {
      const Unit& u = plan_.units[ui];
      const SubsetRun& r = plan_.runs[u.subset];
      if (r.cfg->format == "tfds") {
        if (!read_tfds_unit(u, ui, r)) return;
      } else {
        if (!robo || robo_path != u.file) {
          auto f = RobomimicFile::open(u.file);
          if (!f.ok()) return fail_reader(f.status());
          robo = std::move(f).value();
          robo_path = u.file;
        }
        if (!read_robomimic_unit(u, ui, *robo)) return;
      }
      Job end;
      end.kind = Job::kUnitEnd;
      end.subset = u.subset;
      end.unit = ui;
      if (!push(std::move(end))) return;
    }
    std::lock_guard<std::mutex> lk(mu_);
    reader_finished_ = true;
    cv_jobs_.notify_all();
    cv_done_.notify_all();
  }

  // Worker: jobs -> outcomes until the reader is done or the run aborts.
  void work() {
    WorkerContext ctx;
    auto t = normalize::ObservationTransform::create(plan_.observation);
    if (!t.ok()) {
      std::lock_guard<std::mutex> lk(mu_);
      if (worker_status_.ok()) worker_status_ = t.status();
      abort_ = true;
      cv_done_.notify_all();
      cv_space_.notify_all();
      return;
    }
    ctx.transform = std::move(t).value();
    while (true) {
      Job j;
      {
        std::unique_lock<std::mutex> lk(mu_);
        cv_jobs_.wait(lk, [&] { return abort_ || !jobs_.empty() || reader_finished_; });
        if (abort_ || jobs_.empty()) return;  // aborted, or the reader finished
        j = std::move(jobs_.front());
        jobs_.pop_front();
      }
      Out o;
      if (j.kind == Job::kEpisode) {
        o = process_episode(plan_.runs[j.subset], plan_.input, j, ctx);
      } else if (j.kind == Job::kReadError) {
        o = read_error_outcome(j, plan_.input);
      } else {
        o.kind = j.kind;
        o.subset = j.subset;
        o.unit = j.unit;
      }
      std::lock_guard<std::mutex> lk(mu_);
      done_.emplace(j.seq, std::move(o));
      if (!j.payload.empty() && spare_payloads_.size() < cap_) spare_payloads_.push_back(std::move(j.payload));
      cv_done_.notify_all();
    }
  }

  // Writer (the calling thread): outcomes in sequence order to sink.
  Status deliver(const std::function<Status(Out&)>& sink) {
    while (true) {
      Out o;
      {
        std::unique_lock<std::mutex> lk(mu_);
        cv_done_.wait(lk, [&] { return abort_ || done_.count(written_) || (reader_finished_ && written_ == issued_); });
        if (abort_ && !done_.count(written_)) {
          if (!reader_status_.ok()) return reader_status_;
          if (!worker_status_.ok()) return worker_status_;
          return internal_error("ingest stopped");
        }
        if (!done_.count(written_)) return {};  // all issued jobs written and the reader is done
        o = std::move(done_[written_]);
        done_.erase(written_);
        ++written_;
        cv_space_.notify_one();
      }
      if (!o.fatal.ok()) return o.fatal;
      ROLD_RETURN_IF_ERROR(sink(o));
    }
  }

  void stop() {
    std::lock_guard<std::mutex> lk(mu_);
    abort_ = true;
    cv_jobs_.notify_all();
    cv_space_.notify_all();
  }

 private:
  bool push(Job j) {
    std::unique_lock<std::mutex> lk(mu_);
    cv_space_.wait(lk, [&] { return abort_ || issued_ - written_ < cap_; });
    if (abort_) return false;
    j.seq = issued_++;
    jobs_.push_back(std::move(j));
    cv_jobs_.notify_one();
    return true;
  }

  void fail_reader(const Status& st) {
    std::lock_guard<std::mutex> lk(mu_);
    reader_status_ = st;
    abort_ = true;
    cv_done_.notify_all();
  }

  bool read_tfds_unit(const Unit& u, size_t ui, const SubsetRun& r) {
    auto rd = TfdsShardReader::open(r.tfds->shards[u.shard]);
    if (!rd.ok()) {
      fail_reader(rd.status());
      return false;
    }
    std::string_view payload;
    while (true) {
      auto got = (*rd)->next(&payload);
      if (!got.ok()) {
        Job j;
        j.kind = Job::kReadError;
        j.subset = u.subset;
        j.unit = ui;
        j.file = u.file;
        j.error = got.status();
        j.offset = got.status().offset().value_or((*rd)->position());
        // The damaged record and the rest of its shard (TF stops there too), so that in - out
        // = the drops; at least the one record when the shard holds more than
        // dataset_info.json says.
        const uint64_t read = static_cast<uint64_t>((*rd)->index() + 1);
        const uint64_t expected = r.tfds->shards[u.shard].expected_episodes;
        j.lost = expected > read ? expected - read : 1;
        return push(std::move(j));
      }
      if (!*got) return true;
      Job j;
      j.subset = u.subset;
      j.unit = ui;
      j.file = u.file;
      j.offset = (*rd)->record_offset();
      j.index = (*rd)->index();
      {  // a processed job's buffer: no fresh pages per record
        std::lock_guard<std::mutex> lk(mu_);
        if (!spare_payloads_.empty()) {
          j.payload = std::move(spare_payloads_.back());
          spare_payloads_.pop_back();
        }
      }
      if (j.payload.capacity() < payload.size()) j.payload.reserve(payload.size() + payload.size() / 8);
      j.payload.assign(payload);
      j.bytes = payload.size() + shards::kRecordOverhead;
      if (!push(std::move(j))) return false;
    }
  }

  bool read_robomimic_unit(const Unit& u, size_t ui, RobomimicFile& robo) {
    for (size_t d = u.demo_begin; d < u.demo_end; ++d) {
      Job j;
      j.subset = u.subset;
      j.unit = ui;
      j.file = u.file;
      const std::string& demo = robo.demos()[d];
      j.index = std::atoll(demo.c_str() + demo.find('_') + 1);
      j.offset = 0;
      j.bytes = u.bytes / std::max<size_t>(1, u.demo_end - u.demo_begin);
      RawEpisode ep;
      Status st = robo.read_demo(d, &ep);
      if (!st.ok()) {
        j.kind = Job::kReadError;
        j.error = st;
      } else {
        j.raw = std::move(ep);
      }
      if (!push(std::move(j))) return false;
    }
    return true;
  }

  const IngestPlan& plan_;
  const size_t cap_;
  std::mutex mu_;
  std::condition_variable cv_jobs_, cv_done_, cv_space_;
  std::deque<Job> jobs_;
  std::vector<std::string> spare_payloads_;
  std::map<uint64_t, Out> done_;
  uint64_t issued_ = 0, written_ = 0;
  bool reader_finished_ = false, abort_ = false;
  Status reader_status_, worker_status_;
};

}  // namespace

bool account_outcome(Out& o, normalize::EpisodeCounts* c, normalize::ActionStats* unit_stats) {
  if (o.kind == Job::kReadError) {  // unread episodes still count as input, and as dropped
    c->episodes_in += o.lost;
    c->drops[o.reason] += o.lost;
    add_drop_example(c, std::move(o.example));
    return false;
  }
  c->episodes_in += 1;
  c->steps_in += static_cast<uint64_t>(std::max<int64_t>(o.steps, 0));
  c->bytes_in += o.bytes;
  c->gripper_values += o.gripper_values;
  c->gripper_violations += o.gripper_violations;
  if (!o.keep) {
    c->drops[o.reason] += 1;
    add_drop_example(c, std::move(o.example));
    return false;
  }
  unit_stats->add(o.action.data(), o.mask.data(), o.steps);
  c->episodes_out += 1;
  c->steps_out += static_cast<uint64_t>(o.steps);
  return true;
}

Status run_stages(const IngestPlan& plan, size_t first, size_t last, const StageOptions& options,
                  const std::function<Status(Out&)>& sink) {
  std::vector<size_t> units;
  for (size_t u = first; u < last; ++u) units.push_back(u);
  return run_stages(plan, units, options, sink);
}

Status run_stages(const IngestPlan& plan, const std::vector<size_t>& units, const StageOptions& options,
                  const std::function<Status(Out&)>& sink) {
  const int prev_cv_threads = cv::getNumThreads();
  cv::setNumThreads(1);  // parallelism comes from the workers
  Stages stages(plan, options);
  std::thread reader([&] { stages.read(units); });
  std::vector<std::thread> pool;
  for (int i = 0; i < std::max(1, options.workers); ++i) pool.emplace_back([&] { stages.work(); });
  Status st = stages.deliver(sink);
  stages.stop();
  reader.join();
  for (auto& t : pool) t.join();
  cv::setNumThreads(prev_cv_threads);
  return st;
}

}  // namespace rold::ingest
