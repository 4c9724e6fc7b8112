// `rold bench shards`: write and read+verify throughput of the shard format on ~1 GiB of
// synthetic episodes, each figure the median of several runs, beside the raw disk.
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <vector>

#include "commands.h"
#include "rold/bench/model.h"
#include "rold/bench/timing.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/file_io.h"
#include "rold/shards/reader.h"
#include "rold/shards/synthetic.h"
#include "rold/shards/verify.h"
#include "rold/shards/writer.h"

namespace rold::tools {
namespace {

namespace fs = std::filesystem;
using bench::Clock;
using bench::cpu_seconds;
using bench::median;
using bench::seconds_since;

struct BenchFlags {
  uint64_t size_mib = 1024;
  int runs = 3;
  std::string dir;
  bool keep = false;
};

void drop_caches(const std::string& root) {
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file())
      if (auto f = shards::InputFile::open(e.path().string()); f.ok()) f->drop_cache();
}

int run_bench_shards(const BenchFlags& f) {
  std::string base = f.dir;
  if (base.empty()) base = (fs::temp_directory_path() / ("rold-bench-" + std::to_string(::getpid()))).string();
  std::error_code ec;
  fs::create_directories(base, ec);
  if (ec) return report_failure("bench", io_error("cannot create " + base + ": " + ec.message()));

  // A pool of encoded episodes (2 views of ~8 KB images, 512-D float16 features, 768-D
  // language embedding, 9-D state; 20..200 steps), cycled until the target size.
  shards::SyntheticOptions so;
  so.subset = "bench";
  so.min_steps = 20;
  so.max_steps = 200;
  so.image_bytes = 8000;
  so.feature_dim = 512;
  so.language_embedding_dim = 768;
  const uint64_t target = f.size_mib << 20;
  std::vector<shards::EncodedEpisode> pool;
  shards::EpisodeEncoder encoder;
  shards::Episode e;
  uint64_t pool_bytes = 0;
  auto te = Clock::now();
  for (uint64_t id = 0; id < 64; ++id) {
    shards::make_synthetic_episode(id, so, &e);
    pool.push_back(shards::encode_episode(e, &encoder));
    pool_bytes += pool.back().example.size();
  }
  double encode_mbs = pool_bytes / seconds_since(te) / 1e6;
  std::printf("rold bench shards: %llu MiB per run, %d runs, in %s\n", static_cast<unsigned long long>(f.size_mib),
              f.runs, base.c_str());
  std::printf("  crc32c: %s path\n", shards::crc32c_hardware_available() ? "SSE4.2" : "table");
  std::printf("  episode encode (make + serialize, 1 thread): %.0f MB/s\n", encode_mbs);

  std::vector<double> raw_write, write, verify_hot, verify_hot_cpu, verify_cold, stream_hot;
  uint64_t bytes = 0, episodes = 0;
  const std::string raw_path = base + "/raw.bin";
  std::string block(8u << 20, '\x5a');
  for (int run = 0; run < f.runs; ++run) {
    // The disk alone: the same bytes through the same buffered, fsynced file.
    {
      auto t0 = Clock::now();
      auto out = shards::AtomicFile::create(raw_path);
      if (!out.ok()) return report_failure("bench", out.status());
      for (uint64_t w = 0; w < target; w += block.size())
        if (Status s = out->append(block); !s.ok()) return report_failure("bench", s);
      if (Status s = out->commit(); !s.ok()) return report_failure("bench", s);
      raw_write.push_back(target / seconds_since(t0) / 1e6);
      fs::remove(raw_path);
    }
    const std::string root = base + "/set-" + std::to_string(run);
    fs::remove_all(root);
    auto t0 = Clock::now();
    auto writer = shards::ShardSetWriter::create(root);
    if (!writer.ok()) return report_failure("bench", writer.status());
    bytes = 0;
    episodes = 0;
    for (size_t i = 0; bytes < target; ++i, ++episodes) {
      const shards::EncodedEpisode& ep = pool[i % pool.size()];
      if (Status s = (*writer)->add(ep); !s.ok()) return report_failure("bench", s);
      bytes += ep.example.size() + 16;
    }
    if (Status s = (*writer)->finish(); !s.ok()) return report_failure("bench", s);
    write.push_back(bytes / seconds_since(t0) / 1e6);

    // Hot: the set is in the page cache, so this measures rold, not the disk.
    t0 = Clock::now();
    double c0 = cpu_seconds();
    shards::VerifyReport r = shards::verify_shard_set(root);
    verify_hot.push_back(r.bytes_checked / seconds_since(t0) / 1e6);
    verify_hot_cpu.push_back(r.bytes_checked / (cpu_seconds() - c0) / 1e6);
    if (!r.ok()) return report_failure("bench", internal_error("verify failed: " + r.problems[0].to_string()));

    t0 = Clock::now();
    auto set = shards::ShardSet::open(root);
    if (!set.ok()) return report_failure("bench", set.status());
    auto stream = shards::EpisodeStream::open(*set);
    if (!stream.ok()) return report_failure("bench", stream.status());
    uint64_t n = 0;
    for (;;) {
      auto got = (*stream)->next(&e);
      if (!got.ok()) return report_failure("bench", got.status());
      if (!*got) break;
      ++n;
    }
    stream_hot.push_back(bytes / seconds_since(t0) / 1e6);
    if (n != episodes) return report_failure("bench", internal_error("stream returned a wrong episode count"));

    drop_caches(root);
    t0 = Clock::now();
    r = shards::verify_shard_set(root);
    verify_cold.push_back(r.bytes_checked / seconds_since(t0) / 1e6);
    if (run + 1 < f.runs || !f.keep) fs::remove_all(root);
  }

  // Random access: episodes/s over the last set (rewritten if it was removed).
  std::printf("  episodes per run: %llu (%.1f MB each on average)\n", static_cast<unsigned long long>(episodes),
              bytes / 1e6 / std::max<uint64_t>(episodes, 1));
  std::printf("  raw disk write (buffered + fsync):     median %7.0f MB/s\n", median(raw_write));
  std::printf("  shard write (frame + crc + index + fsync): median %7.0f MB/s  (%.2fx of raw disk)\n", median(write),
              median(write) / median(raw_write));
  std::printf(
      "  read + verify, page cache (1 core):    median %7.0f MB/s wall, %.0f MB per CPU-second (target >= 1500)\n",
      median(verify_hot), median(verify_hot_cpu));
  std::printf("  stream + decode episodes, page cache:  median %7.0f MB/s\n", median(stream_hot));
  std::printf("  read + verify, cold cache (disk):      median %7.0f MB/s\n", median(verify_cold));
  if (!f.keep) fs::remove_all(base);
  return kExitOk;
}

}  // namespace

void add_bench_command(CLI::App& root, Action* action) {
  CLI::App* bench = root.add_subcommand("bench", "Measure rold's throughput on this machine");
  bench->require_subcommand(1);
  auto f = std::make_shared<BenchFlags>();
  CLI::App* c = bench->add_subcommand("shards", "Write and read+verify throughput of the shard format");
  c->add_option("--size-mib", f->size_mib, "Episode bytes per run")->check(CLI::PositiveNumber);
  c->add_option("--runs", f->runs, "Runs; medians are reported")->check(CLI::PositiveNumber);
  c->add_option("--dir", f->dir, "Scratch directory (default: a new one under $TMPDIR or /tmp)");
  c->add_flag("--keep", f->keep, "Keep the last shard set written");
  c->callback([f, action] { *action = [f] { return run_bench_shards(*f); }; });

  for (bool infer : {false, true}) {
    auto o = std::make_shared<bench::BenchOptions>();
    CLI::App* m =
        bench->add_subcommand(infer ? "infer" : "train", infer ? "Time denoising steps and action-chunk sampling"
                                                               : "Time training steps (forward, backward, Adam)");
    m->add_option("--preset", o->preset, "paper | small | tiny")->check(CLI::IsMember({"paper", "small", "tiny"}));
    m->add_option("--kind", o->kind, "ata | lpg | dp")->check(CLI::IsMember({"ata", "lpg", "dp"}));
    m->add_option("--batch", o->batch, "Batch size")->check(CLI::PositiveNumber);
    m->add_option("--steps", o->steps, "Timed runs of each figure, median reported (after 3 warm-up runs)")
        ->check(CLI::PositiveNumber);
    m->add_flag("--cpu-time", o->cpu_time, "Measure process CPU time instead of wall time (loaded machines)");
    m->add_option("--threads", o->threads,
                  infer ? "Inference-session threads (0 = one)"
                        : "Data-parallel replicas, one thread each with single-threaded BLAS (0 = hardware threads)");
    if (infer)
      m->add_flag("!--no-sweep", o->sweep, "Only the step, decode and DDIM-50 figures (no ODE, no sampler sweep)");
    if (infer)
      m->add_option("--checkpoint", o->checkpoint,
                    "A model.safetensors (lpg or dp) instead of random weights of --preset")
          ->check(CLI::ExistingFile);
    m->callback([o, infer, action] {
      *action = [o, infer] {
        Status st = infer ? bench::run_infer_bench(*o) : bench::run_train_bench(*o);
        return st.ok() ? kExitOk : report_failure("bench", st);
      };
    });
  }
  add_bench_serve_command(*bench, action);
}

}  // namespace rold::tools
