// Latents: the model's latents of windows read from a shard set, streamed one batch per
// pool task (server/PROTOCOL.md, "Latents").
#include <algorithm>
#include <filesystem>
#include <string>
#include <type_traits>
#include <vector>

#include "rold/trainer/model_kind.h"

#include "service_impl.h"

namespace rold::server {
namespace fs = std::filesystem;
using namespace detail;

namespace {

constexpr uint32_t kLatentsRows = kLatentsBatchRows;  // per LatentsBatch (and per pool task)
constexpr uint32_t kMaxLatents = 1u << 20;            // n per latents request
constexpr uint32_t kMaxLatentsEpisodes = 4096;        // episodes per latents request

// Rows [first, first + n) of `from` as a batch of their own.
void copy_rows(const trainer::Batch& from, int first, int n, trainer::Batch* to) {
  *to = trainer::Batch{};
  to->B = n;
  to->h = from.h;
  to->A = from.A;
  to->F = from.F;
  to->T = from.T;
  to->S = from.S;
  auto slice = [&](const auto& v, size_t per_row) {
    using V = std::decay_t<decltype(v)>;
    return V(v.begin() + size_t(first) * per_row, v.begin() + size_t(first + n) * per_row);
  };
  const size_t w = size_t(from.h) * from.A;
  to->actions = slice(from.actions, w);
  to->mask = slice(from.mask, w);
  to->img = slice(from.img, size_t(from.F));
  to->state = slice(from.state, size_t(from.S));
  to->lang = slice(from.lang, size_t(from.T));
  to->subset = slice(from.subset, 1);
  to->episode = slice(from.episode, 1);
  to->start = slice(from.start, 1);
  to->instruction = slice(from.instruction, 1);
  to->skill = slice(from.skill, 1);
}

}  // namespace

trainer::WindowOptions latents_window_options(const std::string& shard_set_path, const trainer::ModelConfig& cfg,
                                              const std::vector<std::string>& subsets, uint64_t seed) {
  trainer::WindowOptions wo;
  wo.shards = {shard_set_path};
  wo.horizon = cfg.h;
  wo.subsets = subsets;
  wo.val_fraction = 0;  // latents of every episode, train and validation alike
  wo.use_state = !cfg.obs_agnostic && cfg.S > 0;
  wo.all_views = !cfg.obs_agnostic && cfg.n_img > 1;  // a policy fine-tuned on every view (data.all_views)
  wo.block_episodes = 64;  // 4 windows from each of 64 episodes per block: varied, bounded
  wo.windows_per_episode = 4;
  wo.seed = seed;
  return wo;
}

void Service::Impl::on_latents(const rold_dds_LatentsRequest& r) {
  std::string client = str(r.client_id);
  if (bad_id(client)) return;
  auto err = [&](int32_t code, const std::string& msg) { latents_error(client, r.request_id, 0, code, msg); };
  auto j = std::make_shared<LatentsJob>();
  j->client_id = client;
  j->checkpoint_id = str(r.checkpoint_id);
  j->shard_set = str(r.shard_set);
  j->request_id = r.request_id;
  j->seed = r.seed;
  j->n = r.n;
  if (bad_id(j->checkpoint_id)) return err(rold_dds_ERR_BAD_REQUEST, "checkpoint_id must be 1..256 characters");
  if (j->shard_set.size() > 4096) return err(rold_dds_ERR_BAD_REQUEST, "shard_set is longer than 4096 characters");
  for (uint32_t i = 0; i < r.subsets._length; ++i) j->subsets.push_back(str(r.subsets._buffer[i]));
  j->episodes.assign(r.episodes._buffer, r.episodes._buffer + r.episodes._length);
  if (!j->episodes.empty()) {
    if (j->n != 0) return err(rold_dds_ERR_BAD_REQUEST, "give n or episodes, not both");
    if (j->episodes.size() > kMaxLatentsEpisodes)
      return err(rold_dds_ERR_OVERSIZE, "at most " + std::to_string(kMaxLatentsEpisodes) + " episodes, got " +
                                            std::to_string(j->episodes.size()));
  } else if (j->n == 0 || j->n > kMaxLatents) {
    return err(rold_dds_ERR_OVERSIZE, "n must be 1.." + std::to_string(kMaxLatents) + ", got " + std::to_string(j->n));
  }
  // Admitted once for the whole stream; run_latents releases it after the last batch.
  if (!admit(client)) {
    ++counters.busy;
    return err(rold_dds_ERR_BUSY, "too many requests in flight; retry later");
  }
  if (!pool->try_submit([this, j] { run_latents(j); })) {
    release(client);
    ++counters.busy;
    err(rold_dds_ERR_BUSY, "too many requests in flight; retry later");
  }
}

Result<std::string> Service::Impl::shard_set_path(const std::string& name) const {
  if (opt.shards_dir.empty()) return invalid_argument("this server has no --shards root");
  fs::path rel(name);
  if (rel.is_absolute()) return invalid_argument("shard_set must be relative to the --shards root");
  for (const auto& part : rel)
    if (part == "..") return invalid_argument("shard_set must not contain '..'");
  std::error_code ec;
  fs::path root = fs::weakly_canonical(opt.shards_dir, ec);
  fs::path p = fs::weakly_canonical(fs::path(opt.shards_dir) / rel, ec);
  if (ec || !fs::is_directory(p, ec)) return invalid_argument("no shard set '" + name + "' under the --shards root");
  auto r = std::mismatch(root.begin(), root.end(), p.begin(), p.end());
  if (r.first != root.end()) return invalid_argument("shard_set '" + name + "' leaves the --shards root");
  return p.string();
}

int32_t Service::Impl::open_latents(LatentsJob& j, std::string* msg) {
  auto fail = [&](int32_t code, std::string m) {
    *msg = std::move(m);
    return code;
  };
  auto meta = catalog.find(j.checkpoint_id);
  if (!meta) return fail(rold_dds_ERR_UNKNOWN_CHECKPOINT, "unknown checkpoint '" + j.checkpoint_id + "'");
  auto lm = model_for(*meta);
  if (!lm.ok()) return fail(rold_dds_ERR_IO, "cannot load model: " + lm.status().to_string());
  j.model = lm.value();
  const trainer::ModelConfig& cfg = j.model->model->config();
  if (cfg.kind == trainer::ModelKind::kDp)
    return fail(rold_dds_ERR_UNIMPLEMENTED, "a 'dp' checkpoint has no latent encoder");
  auto root = shard_set_path(j.shard_set);
  if (!root.ok()) return fail(rold_dds_ERR_BAD_REQUEST, root.status().message());
  trainer::WindowOptions wo = latents_window_options(root.value(), cfg, j.subsets, j.seed);
  auto sampler = trainer::WindowSampler::open(wo);
  if (!sampler.ok()) {
    StatusCode c = sampler.status().code();
    *msg = "shard set '" + j.shard_set + "': " + sampler.status().message();
    return c == StatusCode::kNotFound || c == StatusCode::kInvalidArgument ? rold_dds_ERR_BAD_REQUEST : rold_dds_ERR_IO;
  }
  j.sampler = std::move(sampler).value();
  const auto& s = *j.sampler;
  auto dim_err = [&](const std::string& what, int got, int want) {
    return fail(rold_dds_ERR_BAD_REQUEST, "shard set '" + j.shard_set + "' has " + what + " " + std::to_string(got) +
                                              ", the model expects " + std::to_string(want));
  };
  if (!cfg.obs_agnostic && s.views_per_sample() != cfg.n_img)
    return dim_err("image views per window", s.views_per_sample(), cfg.n_img);
  if (!cfg.obs_agnostic && s.feature_dim() != cfg.F) return dim_err("feature dimension", s.feature_dim(), cfg.F);
  if (s.lang_dim() > 0 && s.lang_dim() != cfg.T) return dim_err("language embedding dimension", s.lang_dim(), cfg.T);
  if (s.lang_dim() == 0 && cfg.task_aware)
    return fail(rold_dds_ERR_BAD_REQUEST,
                "the model is task-aware and shard set '" + j.shard_set + "' has no instruction embeddings");
  if (wo.use_state && s.state_dim() != cfg.S) return dim_err("state dimension", s.state_dim(), cfg.S);
  for (int si = 0; si < static_cast<int>(s.subsets().size()); ++si) {
    const auto& st = s.subsets()[si];
    for (uint64_t k : j.episodes) {
      if (k >= st.train_episodes + st.val_episodes)
        return fail(rold_dds_ERR_BAD_REQUEST, "subset '" + st.name + "' has no episode " + std::to_string(k) + " (" +
                                                  std::to_string(st.train_episodes + st.val_episodes) + " episodes)");
      j.todo.emplace_back(si, k);
    }
  }
  return rold_dds_ERR_OK;
}

Status Service::Impl::next_episode_rows(LatentsJob& j, bool* more) {
  while (j.pending_row >= j.pending.B && j.todo_next < j.todo.size()) {
    auto [si, k] = j.todo[j.todo_next++];
    ROLD_RETURN_IF_ERROR(j.sampler->episode_windows(si, k, &j.pending));
    j.pending_row = 0;
  }
  *more = j.pending_row < j.pending.B;
  return Status::ok_status();
}

bool Service::Impl::latents_step(LatentsJob& j) {
  std::string msg;
  if (!j.sampler) {
    int32_t code = open_latents(j, &msg);
    if (code != rold_dds_ERR_OK) {
      latents_error(j.client_id, j.request_id, 0, code, msg);
      return true;
    }
  }
  if (stopping) {  // bounded shutdown: streams end here instead of running to n
    latents_error(j.client_id, j.request_id, j.seq, rold_dds_ERR_BUSY, "the server is shutting down");
    return true;
  }
  const trainer::ModelConfig& cfg = j.model->model->config();
  // This step's windows: sampled, or the next rows of the current episode.
  uint32_t rows = 0;
  bool last = false;
  trainer::Batch b;
  auto read_error = [&](const Status& st) {
    latents_error(j.client_id, j.request_id, j.seq, rold_dds_ERR_IO, "reading windows: " + st.to_string());
    return true;
  };
  if (j.episodes.empty()) {
    rows = std::min(kLatentsRows, j.n - j.sent);
    Status st = j.sampler->next(static_cast<int>(rows), &b);
    if (!st.ok()) return read_error(st);
    last = j.sent + rows == j.n;
  } else {
    bool more = false;
    Status st = next_episode_rows(j, &more);
    if (!st.ok()) return read_error(st);
    // Copy this step's rows out: reading the next episode below reuses `pending`.
    rows = more ? std::min<uint32_t>(kLatentsRows, static_cast<uint32_t>(j.pending.B - j.pending_row)) : 0;
    copy_rows(j.pending, j.pending_row, static_cast<int>(rows), &b);
    j.pending_row += static_cast<int>(rows);
    st = next_episode_rows(j, &more);  // look ahead: is this the last batch?
    if (!st.ok()) return read_error(st);
    last = !more;
  }
  trainer::Inputs<float> in = b.inputs();
  std::vector<float> lang_zero;
  if (b.T == 0) {
    lang_zero.assign(size_t(rows) * cfg.T, 0.0f);  // no embedding: as encode without lang
    in.lang = lang_zero.data();
  }
  if (cfg.obs_agnostic) in.img = in.state = nullptr;
  std::vector<float> z(size_t(rows) * cfg.dz), logvar(size_t(rows) * cfg.dz);
  if (rows > 0) {
    std::lock_guard<std::mutex> lock(j.model->mu);
    if (trainer::is_lpg(cfg.kind))
      j.model->model->lpg_encode(in, z.data());
    else  // lisa: z_e before quantisation, and no log-variance
      j.model->model->ata_encode(in, z.data(), cfg.kind == trainer::ModelKind::kLisa ? nullptr : logvar.data());
  }
  const auto& subsets = j.sampler->subsets();
  std::vector<rold_dds_LatentLabel> labels(rows);
  for (uint32_t r = 0; r < rows; ++r) {
    labels[r].subset = const_cast<char*>(subsets[b.subset[r]].name.c_str());
    labels[r].episode = b.episode[r];
    labels[r].step = static_cast<uint32_t>(b.start[r]);
    labels[r].instruction = const_cast<char*>(b.instruction[r].c_str());
    labels[r].skill = const_cast<char*>(b.skill[r].c_str());
  }
  rold_dds_LatentsBatch out{};
  out.client_id = const_cast<char*>(j.client_id.c_str());
  out.request_id = j.request_id;
  out.code = rold_dds_ERR_OK;
  out.message = const_cast<char*>("");
  out.seq = j.seq;
  out.end_of_stream = last;
  out.dz = static_cast<uint32_t>(cfg.dz);
  out.z = seq_view(z);
  out.labels._maximum = out.labels._length = rows;
  out.labels._buffer = labels.data();
  out.labels._release = false;
  dds_return_t rc = dds_write(reply_writer(w_latents, &IdentityWriters::latents, j.client_id), &out);
  if (rc < 0) {  // the client is gone or stopped reading for the writer's blocking time
    log("latents for " + j.client_id + ": write failed after " + std::to_string(j.sent) +
        " latents: " + dds_strretcode(rc));
    return true;
  }
  ++counters.latents_batches_sent;
  j.sent += rows;
  ++j.seq;
  return out.end_of_stream;
}

void Service::Impl::run_latents(std::shared_ptr<LatentsJob> j) {
  for (;;) {
    if (latents_step(*j)) {
      j->sampler.reset();
      release(j->client_id);
      return;
    }
    if (pool->try_submit([this, j] { run_latents(j); })) return;
  }
}

void Service::Impl::latents_error(const std::string& client, uint64_t rid, uint32_t seq, int32_t code,
                                  const std::string& msg) {
  rold_dds_LatentsBatch b{};
  b.client_id = const_cast<char*>(client.c_str());
  b.request_id = rid;
  b.code = code;
  b.message = const_cast<char*>(msg.c_str());
  b.seq = seq;
  b.end_of_stream = true;
  ++counters.replies_error;
  dds_write(reply_writer(w_latents, &IdentityWriters::latents, client), &b);
}

}  // namespace rold::server
