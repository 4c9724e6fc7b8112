// latents (streamed from a shard set under --shards) and act (policy sampling) over real DDS
// participants on loopback: complete, labelled streams equal to the in-process encoder,
// act replies equal to in-process predict_actions bit for bit, documented errors, and a long
// stream that does not hold up other requests. Also the catalog's hidden directories.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <set>
#include <thread>

#include "rold/server/catalog.h"
#include "rold/server/client.h"
#include "rold/server/service.h"
#include "rold/trainer/data.h"
#include "rold/trainer/policy.h"
#include "server/server_testing.h"
#include "trainer/run_testing.h"

namespace rold::server {
namespace {

using namespace testing;
using trainer::testing_support::write_window_set;

int32_t code_of(const Status& st) {
  // reply_status puts the error name first: "<NAME>: message".
  for (int32_t c = 1; c <= 9; ++c)
    if (st.message().rfind(std::string(error_name(c)) + ":", 0) == 0) return c;
  return -1;
}

// <root>/set: subsets alpha (6 episodes, skills as simulated episodes carry them), beta (6,
// none, as a shard set from before skills) and gamma (3), features F, embeddings T.
std::string make_shards(const std::string& root, const trainer::ModelConfig& cfg) {
  std::string set = root + "/set";
  Status st = write_window_set(set, {{"alpha", 6, 20, "lift"}, {"beta", 6, 20}, {"gamma", 3, 20}}, cfg.F, cfg.T, 0);
  EXPECT_TRUE(st.ok()) << st.to_string();
  return set;
}

// The server counts a batch after dds_write returns, which may be after the client has it:
// wait for the count, then a little longer for any batch that should not be there.
void wait_for_batches_sent(ServerThread& server, uint64_t n) {
  for (int i = 0; i < 200 && server.service().counters().latents_batches_sent < n; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
}

TEST(Catalog, IgnoresHiddenDirectories) {
  std::string root = temp_dir("hidden");
  std::string id = make_checkpoint(root, "run", 1000, 7);
  // The training daemon writes .tmp-step-* and renames it; a hidden tree is never searched.
  for (std::string d : {"run/.tmp-step-0002000", ".hidden/run/step-0000001"}) {
    fs::create_directories(root + "/" + d);
    fs::copy_file(root + "/" + id + "/model.safetensors", root + "/" + d + "/model.safetensors");
    fs::copy_file(root + "/" + id + "/state.json", root + "/" + d + "/state.json");
  }
  Catalog cat(root);
  std::vector<std::string> problems;
  auto found = cat.scan(&problems);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_EQ(found[0].id, id);
  EXPECT_EQ(cat.size(), 1u);
  EXPECT_NEAR(double(found[0].created_unix_ms), double(unix_ms_now()), 600e3) << "Unix ms, not file_clock's";
  // Renamed into place, it becomes a checkpoint.
  fs::rename(root + "/run/.tmp-step-0002000", root + "/run/step-0002000");
  found = cat.scan(&problems);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_EQ(found[0].id, "run/step-0002000");
}

TEST(Service, LatentsStreamIsCompleteLabelledAndEqualsTheEncoder) {
  std::string root = temp_dir("latents");
  auto cfg = tiny_config();
  std::string id = make_checkpoint(root + "/ckpt", "run", 1, 21, cfg);
  std::string set = make_shards(root + "/shards", cfg);
  DdsOptions dds = test_dds("latents");
  ServerThread server(server_options(root + "/ckpt", dds, root + "/shards"));
  auto client = connect_client(dds, "latents");
  ASSERT_TRUE(client);

  LatentsQuery q;
  q.shard_set = "set";
  q.subsets = {"alpha", "beta"};
  q.n = 300;  // 128 + 128 + 44
  q.seed = 5;
  auto rid = client->send_latents(id, q);
  ASSERT_TRUE(rid.ok());
  std::vector<uint32_t> seqs;
  int ends = 0;
  LatentsResult got;
  Status st = client->receive_latents(rid.value(), [&](const LatentsBatchView& b) {
    seqs.push_back(b.seq);
    ends += b.end_of_stream;
    got.dz = b.dz;
    got.z.insert(got.z.end(), b.z.begin(), b.z.end());
    got.labels.insert(got.labels.end(), b.labels.begin(), b.labels.end());
    return Status::ok_status();
  });
  ASSERT_TRUE(st.ok()) << st.to_string();
  ASSERT_EQ(got.labels.size(), 300u);
  EXPECT_EQ(got.dz, uint32_t(cfg.dz));
  EXPECT_EQ(seqs, (std::vector<uint32_t>{0, 1, 2}));
  EXPECT_EQ(ends, 1);
  wait_for_batches_sent(server, 3);
  EXPECT_EQ(server.service().counters().latents_batches_sent, 3u) << "end_of_stream on the last batch, none after";
  std::set<std::string> subsets;
  for (const auto& l : got.labels) {
    subsets.insert(l.subset);
    EXPECT_LT(l.episode, 6u);
    EXPECT_LT(l.step, 22u);
    EXPECT_EQ(l.instruction, "task " + std::to_string(l.episode % 2)) << l.subset << " " << l.episode;
    EXPECT_EQ(l.skill, l.subset == "alpha" ? "lift_" + std::to_string(l.episode % 3) : "") << l.subset << " " << l.episode;
  }
  EXPECT_EQ(subsets, (std::set<std::string>{"alpha", "beta"}));

  // The same windows in process, encoded by the same checkpoint.
  auto model = trainer::load_model(root + "/ckpt/" + id + "/model.safetensors");
  ASSERT_TRUE(model.ok());
  auto sampler = trainer::WindowSampler::open(latents_window_options(set, cfg, q.subsets, q.seed));
  ASSERT_TRUE(sampler.ok()) << sampler.status().to_string();
  size_t row = 0;
  for (uint32_t left = 300; left > 0;) {
    const int B = static_cast<int>(std::min(kLatentsBatchRows, left));
    trainer::Batch b;
    ASSERT_TRUE(sampler.value()->next(B, &b).ok());
    std::vector<float> mean(size_t(B) * cfg.dz), logvar(size_t(B) * cfg.dz);
    model.value()->ata_encode(b.inputs(), mean.data(), logvar.data());
    for (int r = 0; r < B; ++r, ++row) {
      const auto& l = got.labels[row];
      EXPECT_EQ(l.subset, sampler.value()->subsets()[b.subset[r]].name);
      EXPECT_EQ(l.episode, b.episode[r]);
      EXPECT_EQ(int64_t(l.step), b.start[r]);
      EXPECT_EQ(l.instruction, b.instruction[r]);
      ASSERT_TRUE(std::equal(mean.begin() + size_t(r) * cfg.dz, mean.begin() + size_t(r + 1) * cfg.dz,
                             got.z.begin() + row * cfg.dz))
          << "latent " << row;
    }
    left -= B;
  }

  // Deterministic for a seed; another seed, other windows.
  auto again = client->latents(id, q);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again.value().z, got.z);
  q.seed = 6;
  auto other = client->latents(id, q);
  ASSERT_TRUE(other.ok());
  EXPECT_NE(other.value().z, got.z);
}

TEST(Service, LatentsOfChosenEpisodesAreEveryWindowInOrder) {
  std::string root = temp_dir("latents-ep");
  auto cfg = tiny_config();
  std::string id = make_checkpoint(root + "/ckpt", "run", 1, 23, cfg);
  std::string set = make_shards(root + "/shards", cfg);
  DdsOptions dds = test_dds("latents-ep");
  ServerThread server(server_options(root + "/ckpt", dds, root + "/shards"));
  auto client = connect_client(dds, "latents-ep");
  ASSERT_TRUE(client);
  LatentsQuery q;
  q.shard_set = "set";
  q.subsets = {"alpha", "beta"};
  q.episodes = {4, 1};
  auto got = client->latents(id, q);
  ASSERT_TRUE(got.ok()) << got.status().to_string();
  EXPECT_EQ(got.value().batches, 4u) << "one batch per episode (each shorter than 128 windows)";
  wait_for_batches_sent(server, 4);
  EXPECT_EQ(server.service().counters().latents_batches_sent, 4u);
  // In process: the same episodes' windows, subset by subset, episodes in the order asked.
  auto model = trainer::load_model(root + "/ckpt/" + id + "/model.safetensors");
  ASSERT_TRUE(model.ok());
  auto sampler = trainer::WindowSampler::open(latents_window_options(set, cfg, q.subsets, q.seed));
  ASSERT_TRUE(sampler.ok());
  size_t row = 0;
  for (int s = 0; s < 2; ++s)
    for (uint64_t k : q.episodes) {
      trainer::Batch b;
      ASSERT_TRUE(sampler.value()->episode_windows(s, k, &b).ok());
      std::vector<float> mean(size_t(b.B) * cfg.dz), logvar(mean.size());
      model.value()->ata_encode(b.inputs(), mean.data(), logvar.data());
      for (int r = 0; r < b.B; ++r, ++row) {
        ASSERT_LT(row, got.value().labels.size());
        const auto& l = got.value().labels[row];
        EXPECT_EQ(l.subset, q.subsets[s]);
        EXPECT_EQ(l.episode, k);
        EXPECT_EQ(l.step, uint32_t(r));
        ASSERT_TRUE(std::equal(mean.begin() + size_t(r) * cfg.dz, mean.begin() + size_t(r + 1) * cfg.dz,
                               got.value().z.begin() + row * cfg.dz))
            << "latent " << row;
      }
    }
  EXPECT_EQ(row, got.value().labels.size());
  // Errors: an episode a subset does not have; n and episodes together.
  q.subsets = {"gamma"};  // 3 episodes
  auto missing = client->latents(id, q);
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("BAD_REQUEST: subset 'gamma' has no episode 4 (3 episodes)"),
            std::string::npos)
      << missing.status().to_string();
  q.subsets = {};
  q.n = 5;
  auto both = client->latents(id, q);
  ASSERT_FALSE(both.ok());
  EXPECT_NE(both.status().message().find("give n or episodes, not both"), std::string::npos);
}

// A policy fine-tuned on every camera (data.all_views, n_img = 2) encodes windows with both
// views' features, in the sampler's order; a shard set with one view per episode is refused.
TEST(Service, LatentsOfAPolicyOfEveryViewReadEveryView) {
  std::string root = temp_dir("latents-views");
  auto cfg = tiny_config();
  cfg.n_img = 2;
  std::string id = make_checkpoint(root + "/ckpt", "run", 1, 29, cfg);
  ASSERT_TRUE(write_window_set(root + "/shards/two", {{.name = "alpha", .episodes = 4, .views = 2}}, cfg.F, cfg.T, 0).ok());
  make_shards(root + "/shards", cfg);  // "set": one view
  DdsOptions dds = test_dds("latents-views");
  ServerThread server(server_options(root + "/ckpt", dds, root + "/shards"));
  auto client = connect_client(dds, "latents-views");
  ASSERT_TRUE(client);
  LatentsQuery q;
  q.shard_set = "two";
  q.n = 40;
  q.seed = 3;
  auto got = client->latents(id, q);
  ASSERT_TRUE(got.ok()) << got.status().to_string();
  ASSERT_EQ(got.value().labels.size(), 40u);
  auto model = trainer::load_model(root + "/ckpt/" + id + "/model.safetensors");
  ASSERT_TRUE(model.ok());
  trainer::WindowOptions wo = latents_window_options(root + "/shards/two", cfg, {}, q.seed);
  EXPECT_TRUE(wo.all_views);
  auto sampler = trainer::WindowSampler::open(wo);
  ASSERT_TRUE(sampler.ok()) << sampler.status().to_string();
  ASSERT_EQ(sampler.value()->views_per_sample(), 2);
  trainer::Batch b;
  ASSERT_TRUE(sampler.value()->next(40, &b).ok());
  std::vector<float> mean(size_t(b.B) * cfg.dz), logvar(mean.size());
  model.value()->ata_encode(b.inputs(), mean.data(), logvar.data());
  EXPECT_EQ(got.value().z, mean);
  q.shard_set = "set";
  auto one = client->latents(id, q);
  ASSERT_FALSE(one.ok());
  EXPECT_NE(one.status().message().find("BAD_REQUEST: shard set 'set' has"), std::string::npos)
      << one.status().to_string();
}

TEST(Service, LatentsErrorsAreDocumented) {
  std::string root = temp_dir("latents-err");
  auto cfg = tiny_config();
  std::string id = make_checkpoint(root + "/ckpt", "run", 1, 3, cfg);
  auto dp_cfg = tiny_config(trainer::ModelKind::kDp);
  std::string dp = make_checkpoint(root + "/ckpt", "dp", 1, 4, dp_cfg);
  auto wide = tiny_config();
  wide.F = 24;
  std::string wide_id = make_checkpoint(root + "/ckpt", "wide", 1, 5, wide);
  make_shards(root + "/shards", cfg);
  DdsOptions dds = test_dds("latents-err");
  ServerThread server(server_options(root + "/ckpt", dds, root + "/shards"));
  auto client = connect_client(dds, "latents-err");
  ASSERT_TRUE(client);
  auto code = [&](const std::string& ck, LatentsQuery q) {
    auto r = client->latents(ck, q);
    EXPECT_FALSE(r.ok());
    if (!r.ok()) std::printf("  %s\n", r.status().to_string().c_str());
    return r.ok() ? 0 : code_of(r.status());
  };
  LatentsQuery good;
  good.shard_set = "set";
  good.n = 10;
  LatentsQuery q = good;
  EXPECT_EQ(code("no/such", q), rold_dds_ERR_UNKNOWN_CHECKPOINT);
  EXPECT_EQ(code(dp, q), rold_dds_ERR_UNIMPLEMENTED);
  EXPECT_EQ(code(wide_id, q), rold_dds_ERR_BAD_REQUEST) << "feature dimension 16 vs 24";
  q.n = 0;
  EXPECT_EQ(code(id, q), rold_dds_ERR_OVERSIZE);
  q.n = (1u << 20) + 1;
  EXPECT_EQ(code(id, q), rold_dds_ERR_OVERSIZE);
  q = good;
  q.shard_set = "../latents-err";
  EXPECT_EQ(code(id, q), rold_dds_ERR_BAD_REQUEST);
  q.shard_set = "/etc";
  EXPECT_EQ(code(id, q), rold_dds_ERR_BAD_REQUEST);
  q.shard_set = "nothing-here";
  EXPECT_EQ(code(id, q), rold_dds_ERR_BAD_REQUEST);
  q = good;
  q.subsets = {"alpha", "delta"};
  EXPECT_EQ(code(id, q), rold_dds_ERR_BAD_REQUEST);
  // Still serving.
  EXPECT_TRUE(client->latents(id, good).ok());
}

trainer::Inputs<float> act_inputs(const ActInput& a) {
  trainer::Inputs<float> in;
  in.B = 1;
  in.img = a.img.data();
  in.state = a.state.empty() ? nullptr : a.state.data();
  in.lang = a.lang.data();
  return in;
}

ActInput act_input(const trainer::ModelConfig& cfg, uint64_t salt) {
  ActInput a;
  a.img.resize(size_t(cfg.n_img) * cfg.F);
  a.lang.assign(cfg.T, 0.f);
  for (size_t i = 0; i < a.img.size(); ++i) a.img[i] = float(std::cos(0.3 * i + salt));
  a.lang[salt % cfg.T] = 1.f;
  return a;
}

TEST(Service, ActEqualsInProcessPredictActions) {
  std::string root = temp_dir("act");
  auto lpg_cfg = tiny_config(trainer::ModelKind::kLpg);
  auto dp_cfg = tiny_config(trainer::ModelKind::kDp);
  // every policy kind of the paper's Table 1: act (the CVAE), lisa and the non-diffusion LPG too
  auto act_cfg = tiny_config(trainer::ModelKind::kAct);
  auto reg_cfg = tiny_config(trainer::ModelKind::kLpgRegress);
  auto lisa_cfg = tiny_config(trainer::ModelKind::kLisa);
  std::string lpg = make_checkpoint(root, "lpg", 1, 31, lpg_cfg);
  std::string dp = make_checkpoint(root, "dp", 1, 32, dp_cfg);
  std::string act = make_checkpoint(root, "act", 1, 33, act_cfg);
  std::string reg = make_checkpoint(root, "lpg_regress", 1, 34, reg_cfg);
  std::string lisa = make_checkpoint(root, "lisa", 1, 35, lisa_cfg);
  DdsOptions dds = test_dds("act");
  ServerThread server(server_options(root, dds));
  auto client = connect_client(dds, "actor");
  ASSERT_TRUE(client);
  struct Case {
    std::string id, sampler;
    trainer::ModelConfig cfg;
  };
  for (const Case& c : {Case{lpg, "ddim", lpg_cfg}, Case{lpg, "ode", lpg_cfg}, Case{lpg, "ddpm", lpg_cfg},
                        Case{lpg, "dpm2m", lpg_cfg}, Case{dp, "ddim", dp_cfg}, Case{act, "ddim", act_cfg},
                        Case{reg, "ddim", reg_cfg}, Case{lisa, "ddim", lisa_cfg}}) {
    ActInput a = act_input(c.cfg, 3);
    a.sampler = c.sampler;
    a.steps = 20;
    a.has_seed = true;
    a.seed = 77;
    auto got = client->act(c.id, a);
    ASSERT_TRUE(got.ok()) << c.id << " " << c.sampler << ": " << got.status().to_string();
    EXPECT_EQ(got.value().h, uint32_t(c.cfg.h));
    EXPECT_EQ(got.value().a, uint32_t(c.cfg.A));
    auto model = trainer::load_model(root + "/" + c.id + "/model.safetensors");
    ASSERT_TRUE(model.ok());
    trainer::SampleOptions so;
    so.sampler = trainer::parse_sampler(c.sampler).value();
    so.steps = 20;
    so.seed = 77;
    std::vector<float> want(size_t(c.cfg.h) * c.cfg.A);
    ASSERT_TRUE(trainer::predict_actions(*model.value(), act_inputs(a), so, want.data()).ok());
    EXPECT_EQ(got.value().actions, want) << c.id << " " << c.sampler << ": bit for bit";
    // The same seed again (a cached model now) gives the same chunk; another seed another one
    // (act, lisa and the non-diffusion LPG are deterministic: the same one).
    EXPECT_EQ(client->act(c.id, a).value().actions, want);
    a.seed = 78;
    const bool sampled = c.cfg.kind == trainer::ModelKind::kLpg || c.cfg.kind == trainer::ModelKind::kDp;
    EXPECT_EQ(client->act(c.id, a).value().actions != want, sampled);
  }
}

TEST(Service, ActErrorsAreDocumented) {
  std::string root = temp_dir("act-err");
  auto cfg = tiny_config(trainer::ModelKind::kLpg);
  std::string lpg = make_checkpoint(root, "lpg", 1, 41, cfg);
  std::string ata = make_checkpoint(root, "ata", 1, 42, tiny_config(trainer::ModelKind::kAta));
  DdsOptions dds = test_dds("act-err");
  ServerThread server(server_options(root, dds));
  auto client = connect_client(dds, "act-err");
  ASSERT_TRUE(client);
  auto err = [&](const std::string& ck, const ActInput& a) {
    auto r = client->act(ck, a);
    EXPECT_FALSE(r.ok());
    return r.ok() ? std::string("ok") : r.status().to_string();
  };
  auto has = [](const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; };
  ActInput good = act_input(cfg, 1);
  good.steps = 5;
  EXPECT_TRUE(has(err("no/such", good), "UNKNOWN_CHECKPOINT"));
  EXPECT_TRUE(has(err(ata, good), "UNIMPLEMENTED: an 'ata' checkpoint is not a policy"));
  ActInput a = good;
  a.img.pop_back();
  EXPECT_TRUE(has(err(lpg, a), "BAD_REQUEST: img has 15 floats, expected 16 (n_img x F)")) << err(lpg, a);
  a = good;
  a.lang.push_back(0);
  EXPECT_TRUE(has(err(lpg, a), "BAD_REQUEST: lang has 9 floats, expected 8"));
  a = good;
  a.state = {1.f};
  EXPECT_TRUE(has(err(lpg, a), "BAD_REQUEST: state has 1 floats, expected 0"));
  a = good;
  a.img[2] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_TRUE(has(err(lpg, a), "NOT_FINITE"));
  a = good;
  a.lang[0] = std::numeric_limits<float>::infinity();
  EXPECT_TRUE(has(err(lpg, a), "NOT_FINITE"));
  a = good;
  a.sampler = "euler";
  EXPECT_TRUE(has(err(lpg, a), "BAD_REQUEST: sampler must be ddpm, ddim, ode or dpm2m"));
  a = good;
  a.steps = 0;
  EXPECT_TRUE(has(err(lpg, a), "BAD_REQUEST: ddim steps must be 1..1000, got 0"));
  a.steps = 5000;
  EXPECT_TRUE(has(err(lpg, a), "BAD_REQUEST"));
  // Unseeded requests work (the server draws the seed).
  a = good;
  a.has_seed = false;
  EXPECT_TRUE(client->act(lpg, a).ok());
}

TEST(Service, LongLatentsStreamDoesNotBlockEncode) {
  std::string root = temp_dir("latents-busy");
  auto cfg = tiny_config();
  std::string id = make_checkpoint(root + "/ckpt", "run", 1, 51, cfg);
  make_shards(root + "/shards", cfg);
  DdsOptions dds = test_dds("latents-busy");
  ServiceOptions so = server_options(root + "/ckpt", dds, root + "/shards");
  so.workers = 1;  // one worker: only the per-batch re-queueing lets the encode through
  ServerThread server(so);
  auto streamer = connect_client(dds, "streamer");
  auto encoder = connect_client(dds, "encoder");
  ASSERT_TRUE(streamer && encoder);
  LatentsQuery q;
  q.shard_set = "set";
  q.n = 40000;
  const uint64_t total = (q.n + kLatentsBatchRows - 1) / kLatentsBatchRows;
  auto rid = streamer->send_latents(id, q);
  ASSERT_TRUE(rid.ok());
  uint64_t sent_when_encoded = 0;
  size_t rows = 0;
  bool encoded = false;
  auto t0 = std::chrono::steady_clock::now();
  double encode_ms = 0;
  Status st = streamer->receive_latents(rid.value(), [&](const LatentsBatchView& b) {
    rows += b.labels.size();
    if (b.seq == 0) {  // the stream is running on the only worker: an encode now
      EncodeInput in;
      in.batch = 1;
      in.actions.assign(size_t(cfg.h) * cfg.A, 0.1f);
      in.img.assign(size_t(cfg.n_img) * cfg.F, 0.2f);
      auto t = std::chrono::steady_clock::now();
      auto e = encoder->encode(id, in);
      encode_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t).count();
      sent_when_encoded = server.service().counters().latents_batches_sent;
      encoded = e.ok();
      EXPECT_TRUE(e.ok()) << e.status().to_string();
    }
    return Status::ok_status();
  });
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(st.ok()) << st.to_string();
  EXPECT_TRUE(encoded);
  EXPECT_EQ(rows, size_t(q.n));
  EXPECT_LT(sent_when_encoded, total) << "the encode was answered only after the whole stream was sent";
  std::printf(
      "latents: %u streamed in %.2f s (%.0f latents/s, d=%d test model, 1 worker); concurrent encode "
      "answered after %llu of %llu batches, in %.1f ms\n",
      q.n, secs, q.n / secs, cfg.d, static_cast<unsigned long long>(sent_when_encoded),
      static_cast<unsigned long long>(total), encode_ms);
}

// Figures for docs/server.md: act latency of the "tiny" preset (d = 128) and latents/s.
TEST(Service, ActLatencyAndLatentsThroughputOfTheTinyPreset) {
  std::string root = temp_dir("bench");
  auto lpg_cfg = trainer::ModelConfig::preset_config("tiny", trainer::ModelKind::kLpg).value();
  auto ata_cfg = trainer::ModelConfig::preset_config("tiny", trainer::ModelKind::kAta).value();
  std::string lpg = make_checkpoint(root + "/ckpt", "lpg", 1, 61, lpg_cfg);
  std::string ata = make_checkpoint(root + "/ckpt", "ata", 1, 62, ata_cfg);
  Status ws = write_window_set(root + "/shards/set", {{"alpha", 40, 60}}, ata_cfg.F, ata_cfg.T, 0);
  ASSERT_TRUE(ws.ok()) << ws.to_string();
  DdsOptions dds = test_dds("bench");
  ServerThread server(server_options(root + "/ckpt", dds, root + "/shards"));
  auto client = connect_client(dds, "bench", 30000);
  ASSERT_TRUE(client);
  ActInput a = act_input(lpg_cfg, 2);
  a.has_seed = true;
  for (const char* sampler : {"ddim", "ode"}) {
    a.sampler = sampler;
    a.steps = 50;
    std::vector<double> ms;
    for (int i = 0; i < 11; ++i) {
      a.seed = i;
      auto t = std::chrono::steady_clock::now();
      auto r = client->act(lpg, a);
      ASSERT_TRUE(r.ok()) << r.status().to_string();
      ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t).count());
    }
    std::sort(ms.begin() + 1, ms.end());  // the first loads the model
    std::printf("act %s%s (tiny lpg, d=%d, h=%d): p50 %.1f ms, max %.1f ms over 10 (first, with load: %.1f ms)\n",
                sampler, std::string(sampler) == "ddim" ? "-50" : "", lpg_cfg.d, lpg_cfg.h, ms[5], ms[10], ms[0]);
  }
  LatentsQuery q;
  q.shard_set = "set";
  q.n = 2048;
  for (const char* when : {"cold: model load + sampler open", "warm: sampler open"}) {
    auto t = std::chrono::steady_clock::now();
    auto r = client->latents(ata, q);
    double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    ASSERT_EQ(r.value().labels.size(), size_t(q.n));
    std::printf("latents (tiny ata, d=%d, h=%d, F=%d, one stream): %u in %.2f s = %.0f latents/s (%s)\n", ata_cfg.d,
                ata_cfg.h, ata_cfg.F, q.n, secs, q.n / secs, when);
  }
}

}  // namespace
}  // namespace rold::server
