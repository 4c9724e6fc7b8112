// The training daemon: overfitting, exact resume, corrupt-checkpoint fallback, one writer per
// run directory, stop with a loadable checkpoint, fine-tuning with the state token,
// configuration errors.
#include "rold/trainer/run.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <thread>
#include <vector>

#include "rold/normalize/stats.h"
#include "rold/shards/dir_lock.h"
#include "rold/shards/file_io.h"
#include "rold/shards/safetensors.h"
#include "rold/shards/writer.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/checkpoint_dir.h"
#include "run_testing.h"
#include "shards/testing.h"

namespace rold::trainer {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using testing_support::metrics_of;
using testing_support::small_run;

TEST(Run, OverfitsATinySetToNearZeroReconstruction) {
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/shards", {{"a", 2, 24}}, 16, 8, 0).ok());
  RunConfig c = small_run(root + "/run", root + "/shards");
  c.data.val_fraction = 0;  // everything is training data: overfitting is the point
  c.steps = 1200;
  c.optim.peak_lr = 3e-3;
  c.validate_every = 1200;
  c.checkpoint_every = 1200;
  c.log_every = 20;
  c.kl_weight = 1e-4;
  auto r = run_training(c);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_TRUE(r.value().finished);
  auto m = metrics_of(c.run_dir);
  ASSERT_GT(m.size(), 10u);
  const double first = m.front()["mse"].get<double>();
  double last = 1e9;
  for (const auto& j : m)
    if (j.contains("mse")) last = j["mse"].get<double>();
  std::printf("overfit: reconstruction mse %.4g -> %.4g\n", first, last);
  EXPECT_LT(last, 0.01) << "first " << first;
  EXPECT_LT(last, 0.05 * first);
}

TEST(Run, ResumeGivesTheSameLossesAsAnUninterruptedRun) {
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/shards", {{"a", 6, 30}, {"b", 4, 20}}, 16, 8, 0).ok());
  std::vector<double> last_loss;
  for (int threads : {1, 2}) {  // 2: data-parallel replicas, re-made at the resume
    SCOPED_TRACE("threads " + std::to_string(threads));
    const std::string t = std::to_string(threads);
    RunConfig full = small_run(root + "/full" + t, root + "/shards");
    full.threads = threads;
    auto a = run_training(full);
    ASSERT_TRUE(a.ok()) << a.status().to_string();
    ASSERT_TRUE(a.value().finished);

    RunConfig part = small_run(root + "/part" + t, root + "/shards");
    part.threads = threads;
    part.stop_after = 27;  // checkpoints at 20 and (stop) 27
    auto b1 = run_training(part);
    ASSERT_TRUE(b1.ok()) << b1.status().to_string();
    EXPECT_FALSE(b1.value().finished);
    EXPECT_EQ(b1.value().step, 27);
    part.stop_after = -1;
    auto b2 = run_training(part);
    ASSERT_TRUE(b2.ok()) << b2.status().to_string();
    EXPECT_TRUE(b2.value().resumed);
    EXPECT_TRUE(b2.value().finished);
    const auto ma = metrics_of(full.run_dir), mb = metrics_of(part.run_dir);
    ASSERT_EQ(ma.size(), mb.size());
    for (size_t i = 0; i < ma.size(); ++i) EXPECT_EQ(ma[i].dump(), mb[i].dump()) << "line " << i;
    // The final weights are identical too.
    EXPECT_TRUE(shards::read_file(a.value().last_checkpoint + "/model.safetensors").value() ==
                shards::read_file(b2.value().last_checkpoint + "/model.safetensors").value())
        << "the final weights differ";
    // Running a finished run again changes nothing.
    auto b3 = run_training(part);
    ASSERT_TRUE(b3.ok());
    EXPECT_TRUE(b3.value().finished);
    EXPECT_EQ(metrics_of(part.run_dir).size(), mb.size());
    double loss = 0;
    for (const auto& j : ma)
      if (j.contains("loss")) loss = j["loss"].get<double>();
    last_loss.push_back(loss);
  }
  // The thread count changes only the rounding of the gradient sums.
  EXPECT_NEAR(last_loss[0], last_loss[1], 1e-3 * std::abs(last_loss[0]));
}

// With optim.ema_decay, a checkpoint's model file is the EMA of the weights (what eval and the
// next phase read), the optimizer file keeps the raw weights, validation reads the EMA, and a
// stopped run resumes to the same files as an uninterrupted one.
TEST(Run, EmaWeightsAreTheCheckpointsModelAndResumeExactly) {
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/shards", {{"a", 6, 30}, {"b", 4, 20}}, 16, 8, 0).ok());
  RunConfig full = small_run(root + "/full", root + "/shards");
  full.optim.ema_decay = 0.99;
  auto a = run_training(full);
  ASSERT_TRUE(a.ok()) << a.status().to_string();
  ASSERT_TRUE(a.value().finished);
  const std::string ck = a.value().last_checkpoint;
  auto model = load_model(ck + "/model.safetensors");
  ASSERT_TRUE(model.ok()) << model.status().to_string();
  Adam adam(0, {});
  Ema ema;
  AlignedVector<float> raw;
  ASSERT_TRUE(load_optimizer(ck + "/optim.safetensors", (*model)->params(), &adam, &ema, &raw).ok());
  const auto& v = (*model)->params().values();
  ASSERT_EQ(ema.shadow().size(), raw.size());
  size_t differ = 0;
  for (size_t i = 0; i < raw.size(); ++i) {
    ASSERT_EQ(v[i], ema.shadow()[i]) << i;  // the model file is the average
    differ += raw[i] != ema.shadow()[i];
  }
  EXPECT_GT(differ, raw.size() / 2) << "the raw weights should differ from their average";

  // Without EMA, the same run's weights are the raw ones: the average is not a no-op.
  RunConfig plain = small_run(root + "/plain", root + "/shards");
  auto p = run_training(plain);
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  auto plain_model = load_model(p.value().last_checkpoint + "/model.safetensors");
  ASSERT_TRUE(plain_model.ok());
  size_t same_as_raw = 0;
  for (size_t i = 0; i < raw.size(); ++i) same_as_raw += (*plain_model)->params().values()[i] == raw[i];
  EXPECT_EQ(same_as_raw, raw.size()) << "EMA must not change the training trajectory";

  RunConfig part = small_run(root + "/part", root + "/shards");
  part.optim.ema_decay = 0.99;
  part.stop_after = 27;
  ASSERT_TRUE(run_training(part).ok());
  part.stop_after = -1;
  auto b = run_training(part);
  ASSERT_TRUE(b.ok()) << b.status().to_string();
  EXPECT_TRUE(b.value().resumed);
  for (const char* f : {"/model.safetensors", "/optim.safetensors"})
    EXPECT_TRUE(shards::read_file(ck + f).value() == shards::read_file(b.value().last_checkpoint + f).value()) << f;
  const auto ma = metrics_of(full.run_dir), mb = metrics_of(part.run_dir);
  ASSERT_EQ(ma.size(), mb.size());
  for (size_t i = 0; i < ma.size(); ++i) EXPECT_EQ(ma[i].dump(), mb[i].dump()) << "line " << i;
}

// train.scale_latents: the lpg phase measures 1 / the std of the frozen ATA's posterior
// samples, keeps it in the checkpoint's config and trains on the same batches as without;
// resume keeps the value and the losses.
TEST(Run, ScaleLatentsIsMeasuredKeptAndResumedExactly) {
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/oxe", {{"a", 6, 30}, {"b", 6, 24}}, 16, 8, 0).ok());
  RunConfig ata = small_run(root + "/ata", root + "/oxe");
  ata.steps = 20;
  ASSERT_TRUE(run_training(ata).ok());
  auto lpg_run = [&](const std::string& name, bool scale, int64_t stop_after, std::vector<std::string>* log) {
    RunConfig c = small_run(root + "/" + name, root + "/oxe", "lpg");
    c.steps = 40;
    c.init_ata = ata.run_dir;
    c.scale_latents = scale;
    c.stop_after = stop_after;
    return run_training(c, {.log = [log](const std::string& s) {
                              if (log) log->push_back(s);
                            }});
  };
  std::vector<std::string> log;
  auto full = lpg_run("full", true, -1, &log);
  ASSERT_TRUE(full.ok()) << full.status().to_string();
  auto m = load_model(full.value().last_checkpoint + "/model.safetensors").value();
  const double s = m->config().latent_scale;
  EXPECT_TRUE(s > 0 && std::isfinite(s) && s != 1.0) << s;
  bool logged = false;
  for (const auto& l : log) logged |= l.find("latent scale") != std::string::npos;
  EXPECT_TRUE(logged);

  // The std of the ATA's latents of the sampler's first 16 batches: its posterior samples
  // (rng given: approximate, the noise is not the run's) or its means (exact).
  auto latent_std = [&](Rng* r) {
    auto sampler = WindowSampler::open(small_run("", root + "/oxe").data).value();
    auto a = load_model(ata.run_dir + "/step-0000020/model.safetensors").value();
    double sum = 0, sum2 = 0;
    size_t n = 0;
    for (int i = 0; i < 16; ++i) {
      Batch b;
      EXPECT_TRUE(sampler->next(16, &b).ok());
      std::vector<float> mean(size_t(b.B) * a->config().dz), lv(mean.size());
      a->ata_encode(b.inputs(), mean.data(), lv.data());
      for (size_t k = 0; k < mean.size(); ++k) {
        const double z = r ? mean[k] + std::exp(0.5 * lv[k]) * r->normal() : double(mean[k]);
        sum += z;
        sum2 += z * z;
      }
      n += mean.size();
    }
    return std::sqrt(sum2 / n - (sum / n) * (sum / n));
  };
  Rng r(99);
  const double sd = latent_std(&r);
  EXPECT_NEAR(s * sd, 1.0, 0.1) << "scale " << s << ", std " << sd;

  // Without it: scale 1, and the same training batches (the first train loss of the phase
  // differs only through the scale, so compare the sampler positions of the checkpoints).
  auto plain = lpg_run("plain", false, -1, nullptr);
  ASSERT_TRUE(plain.ok());
  EXPECT_EQ(load_model(plain.value().last_checkpoint + "/model.safetensors").value()->config().latent_scale, 1.0);
  auto state_of = [](const std::string& ck) {
    return json::parse(shards::read_file(ck + "/" + kStateFile).value())["sampler"];
  };
  EXPECT_EQ(state_of(full.value().last_checkpoint), state_of(plain.value().last_checkpoint));
  EXPECT_NE(metrics_of(root + "/full").back().dump(), metrics_of(root + "/plain").back().dump());

  // train.lpg_latent: mean: the LPG learns the posterior means, and the scale is exactly 1 /
  // their std over the same batches.
  {
    RunConfig c = small_run(root + "/mean", root + "/oxe", "lpg");
    c.steps = 20;
    c.init_ata = ata.run_dir;
    c.scale_latents = true;
    c.lpg_on_mean = true;
    auto r = run_training(c);
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    const double sm = load_model(r.value().last_checkpoint + "/model.safetensors").value()->config().latent_scale;
    const double sd_means = latent_std(nullptr);
    EXPECT_NEAR(sm * sd_means, 1.0, 1e-4) << "scale " << sm << ", std of the means " << sd_means;
    EXPECT_GT(sm, s) << "the means spread less than the posterior samples";
    EXPECT_NE(metrics_of(root + "/mean").front().dump(), metrics_of(root + "/full").front().dump());
  }

  // Resume: the scale and every loss as the uninterrupted run's.
  ASSERT_TRUE(lpg_run("part", true, 17, nullptr).ok());
  auto rest = lpg_run("part", true, -1, nullptr);
  ASSERT_TRUE(rest.ok()) << rest.status().to_string();
  EXPECT_TRUE(rest.value().resumed);
  EXPECT_EQ(load_model(rest.value().last_checkpoint + "/model.safetensors").value()->config().latent_scale, s);
  const auto ma = metrics_of(root + "/full"), mb = metrics_of(root + "/part");
  ASSERT_EQ(ma.size(), mb.size());
  for (size_t i = 0; i < ma.size(); ++i) EXPECT_EQ(ma[i].dump(), mb[i].dump()) << "line " << i;
}

TEST(Run, CorruptLatestCheckpointFallsBackToThePrevious) {
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/shards", {{"a", 6, 30}}, 16, 8, 0).ok());
  RunConfig c = small_run(root + "/run", root + "/shards");
  c.stop_after = 40;  // checkpoints at 20 and 40
  ASSERT_TRUE(run_training(c).ok());
  const std::string latest = c.run_dir + "/step-0000040";
  ASSERT_TRUE(fs::exists(latest + "/model.safetensors"));
  // One flipped byte in the middle of the weights.
  {
    std::fstream f(latest + "/model.safetensors", std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(fs::file_size(latest + "/model.safetensors") / 2));
    char ch = 0;
    f.read(&ch, 1);
    f.seekp(-1, std::ios::cur);
    ch ^= 0x40;
    f.write(&ch, 1);
  }
  std::vector<std::string> messages;
  auto found = find_checkpoint(c.run_dir, &messages);
  ASSERT_TRUE(found.ok());
  EXPECT_EQ(found.value().step, 20);
  ASSERT_EQ(messages.size(), 1u);
  EXPECT_NE(messages[0].find("step-0000040/model.safetensors"), std::string::npos) << messages[0];
  EXPECT_NE(messages[0].find("CRC-32C"), std::string::npos) << messages[0];
  // A truncated state.json of the same checkpoint is rejected too.
  ASSERT_TRUE(shards::write_file_atomic(latest + "/state.json", "{\"step\": 40, \"fil").ok());
  messages.clear();
  EXPECT_EQ(find_checkpoint(c.run_dir, &messages).value().step, 20);
  EXPECT_NE(messages.at(0).find("state.json"), std::string::npos) << messages[0];
  // When no checkpoint is usable, the run is refused rather than overwritten.
  {
    RunConfig all_bad = c;
    all_bad.run_dir = root + "/run-all-bad";
    fs::copy(c.run_dir, all_bad.run_dir, fs::copy_options::recursive);
    ASSERT_TRUE(shards::write_file_atomic(all_bad.run_dir + "/step-0000020/model.safetensors", "garbage").ok());
    all_bad.stop_after = -1;
    auto r = run_training(all_bad);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.status().message().find("none is usable"), std::string::npos) << r.status().to_string();
    EXPECT_TRUE(fs::exists(all_bad.run_dir + "/step-0000020/state.json"));
  }
  // Training resumes from step 20, says so, and completes.
  c.stop_after = -1;
  std::vector<std::string> log;
  auto r = run_training(c, {.log = [&](const std::string& s) { log.push_back(s); }});
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_TRUE(r.value().finished);
  EXPECT_EQ(r.value().resumed_from, fs::absolute(c.run_dir + "/step-0000020").lexically_normal().string());
  ASSERT_FALSE(r.value().messages.empty());
  EXPECT_NE(r.value().messages[0].find("rejected"), std::string::npos);
}

TEST(Run, ARunDirectoryAnotherWriterHoldsIsRefusedAndLeftAsItWas) {
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/shards", {{"a", 6, 30}}, 16, 8, 0).ok());
  RunConfig c = small_run(root + "/run", root + "/shards");
  c.stop_after = 20;
  ASSERT_TRUE(run_training(c).ok());
  EXPECT_FALSE(fs::exists(c.run_dir + "/.rold.lock")) << "released at the end of the run";
  c.stop_after = -1;
  {
    auto other = shards::DirLock::acquire(c.run_dir, "rold train");  // another open file: another writer
    ASSERT_TRUE(other.ok()) << other.status().to_string();
    const auto before = shards::testing::files_under(c.run_dir);
    auto r = run_training(c);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kAlreadyExists);
    EXPECT_NE(r.status().message().find("is in use: another rold train (pid " + std::to_string(::getpid()) + ","),
              std::string::npos)
        << r.status().message();
    EXPECT_TRUE(shards::testing::files_under(c.run_dir) == before) << "the refused run changed the holder's files";
  }
  auto r = run_training(c);  // released: the run goes on from its checkpoint
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_TRUE(r.value().resumed);
  EXPECT_TRUE(r.value().finished);
}

TEST(Run, StopRequestWritesALoadableCheckpoint) {
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/shards", {{"a", 6, 30}}, 16, 8, 0).ok());
  RunConfig c = small_run(root + "/run", root + "/shards");
  c.steps = 100000;
  std::atomic<bool> stop{false};
  RunHooks hooks;
  hooks.stop = &stop;
  std::thread t([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    stop = true;
  });
  auto r = run_training(c, hooks);
  t.join();
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_FALSE(r.value().finished);
  EXPECT_GT(r.value().step, 0);
  auto info = check_checkpoint(r.value().last_checkpoint);
  ASSERT_TRUE(info.ok()) << info.status().to_string();
  EXPECT_EQ(info.value().step, r.value().step);
  auto m = load_model(r.value().last_checkpoint + "/model.safetensors");
  ASSERT_TRUE(m.ok()) << m.status().to_string();
  EXPECT_EQ(m.value()->config().d, 32);
  auto status = json::parse(shards::read_file(c.run_dir + "/status.json").value());
  EXPECT_EQ(status["state"], "stopped");
  EXPECT_EQ(status["step"], r.value().step);
  EXPECT_EQ(shards::read_file(c.run_dir + "/latest").value(),
            fs::path(r.value().last_checkpoint).filename().string() + "\n");
  // Every way of naming that checkpoint resolves to its model file: the step dir, the run
  // dir, the `latest` pointer, the file itself.
  const std::string model = r.value().last_checkpoint + "/model.safetensors";
  for (const std::string& p : {r.value().last_checkpoint, c.run_dir, c.run_dir + "/latest", model}) {
    auto got = resolve_model_path(p);
    ASSERT_TRUE(got.ok()) << p << ": " << got.status().to_string();
    EXPECT_EQ(fs::canonical(*got), fs::canonical(model)) << p;
  }
  EXPECT_EQ(resolve_model_path(c.run_dir + "/nothing").status().code(), StatusCode::kNotFound);
}

TEST(Run, PretrainThenFinetuneAddsTheStateToken) {
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/oxe", {{"a", 6, 30}, {"b", 6, 24}}, 16, 8, 0).ok());
  ASSERT_TRUE(testing_support::write_window_set(root + "/down", {{"lift", 6, 30}}, 16, 8, 5, /*downstream=*/true).ok());
  RunConfig ata = small_run(root + "/ata", root + "/oxe");
  ata.steps = 20;
  ASSERT_TRUE(run_training(ata).ok());
  RunConfig lpg = small_run(root + "/lpg", root + "/oxe", "lpg");
  lpg.steps = 20;
  lpg.init_ata = ata.run_dir;
  auto rl = run_training(lpg);
  ASSERT_TRUE(rl.ok()) << rl.status().to_string();
  auto lm = load_model(rl.value().last_checkpoint + "/model.safetensors").value();
  EXPECT_EQ(lm->config().kind, ModelKind::kLpg);
  EXPECT_EQ(lm->config().S, 0);

  RunConfig ft = small_run(root + "/ft", root + "/down", "finetune");
  ft.data.use_state = true;
  ft.init_ata = ata.run_dir;
  ft.init_lpg = lpg.run_dir;
  ft.steps = 20;
  ft.finetune_ata_steps = 20;
  std::vector<std::string> log;
  auto rf = run_training(ft, {.log = [&](const std::string& s) { log.push_back(s); }});
  ASSERT_TRUE(rf.ok()) << rf.status().to_string();
  EXPECT_TRUE(rf.value().finished);
  EXPECT_EQ(rf.value().step, 40);
  auto fm = load_model(rf.value().last_checkpoint + "/model.safetensors").value();
  EXPECT_EQ(fm->config().kind, ModelKind::kLpg);
  EXPECT_EQ(fm->config().S, 5);
  // final_model_config: the model a run ends with, from the data alone; its count is that of
  // the model file (the fine-tuned LPG with its autoencoder; the ATA of the ata stage).
  for (const auto& [run, ckpt] : {std::pair(ft, rf.value().last_checkpoint), std::pair(ata, ata.run_dir + "/step-0000020")}) {
    auto fc = final_model_config(run);
    ASSERT_TRUE(fc.ok()) << fc.status().to_string();
    EXPECT_EQ(fc->kind, run.stage == "finetune" ? ModelKind::kLpg : ModelKind::kAta);
    EXPECT_EQ(fc->S, run.stage == "finetune" ? 5 : 0);
    EXPECT_EQ(parameter_count(*fc), shards::SafetensorsFile::read(ckpt + "/model.safetensors").value().values())
        << run.stage;
  }
  ModelConfig wider = final_model_config(ft).value();
  const int64_t at_preset = parameter_count(wider);
  wider.d += wider.heads * 2;
  EXPECT_GT(parameter_count(wider), at_preset);
  bool said_new = false;
  for (const auto& l : log)
    said_new |= l.find("new parameters: low_dim_emb.weight low_dim_emb.bias") != std::string::npos;
  EXPECT_TRUE(said_new);
  // The fine-tuned LPG carries the fine-tuned ATA (the ata phase's end) as its autoencoder.
  auto ata_end = load_model(root + "/ft/step-0000020/model.safetensors").value();
  EXPECT_EQ(ata_end->config().kind, ModelKind::kAta);
  const auto* src = ata_end->params().find("action_head.weight");
  const auto* dst = fm->params().find("autoencoder.action_head.weight");
  ASSERT_TRUE(src && dst);
  for (size_t i = 0; i < src->size; ++i)
    ASSERT_EQ(ata_end->params().values()[src->offset + i], fm->params().values()[dst->offset + i]);
  // A mismatched pre-trained model is refused with the tensors that do not fit.
  RunConfig bad = ft;
  bad.run_dir = root + "/ft-bad";
  bad.model["d"] = 64;
  auto rb = run_training(bad);
  ASSERT_FALSE(rb.ok());
  EXPECT_NE(rb.status().message().find("does not fit"), std::string::npos) << rb.status().to_string();
  // So is an LPG trained for another target: same shapes, another function.
  RunConfig x0 = ft;
  x0.run_dir = root + "/ft-x0";
  x0.model["prediction"] = "sample";
  auto rx = run_training(x0);
  ASSERT_FALSE(rx.ok());
  EXPECT_NE(rx.status().message().find("model.safetensors predicts epsilon, and this run's model.prediction is sample"),
            std::string::npos)
      << rx.status().to_string();
  // model.prediction serves the finetune run's two phases: its ATA ignores it, its LPG learns x0.
  RunConfig lpg_x0 = lpg;
  lpg_x0.run_dir = root + "/lpg-x0";
  lpg_x0.model["prediction"] = "sample";
  ASSERT_TRUE(run_training(lpg_x0).ok());
  x0.init_lpg = lpg_x0.run_dir;
  x0.run_dir = root + "/ft-x0-2";
  auto rx2 = run_training(x0);
  ASSERT_TRUE(rx2.ok()) << rx2.status().to_string();
  EXPECT_EQ(load_model(root + "/ft-x0-2/step-0000020/model.safetensors").value()->config().kind, ModelKind::kAta);
  EXPECT_EQ(load_model(rx2.value().last_checkpoint + "/model.safetensors").value()->config().prediction,
            Prediction::kSample);
}

// Found by run_config_fuzz (tests/fuzz/corpus/run_config/): nan, inf and 1e999 were taken as
// numbers (written to run.json as null, so a resume failed), an integer out of range was
// clamped, and text that is not UTF-8 made writing run.json throw.
TEST(Run, ConfigurationNumbersThatAreNotFiniteAndTextThatIsNotUtf8AreErrors) {
  for (const char* v : {"nan", ".inf", "inf", "1e999"}) {
    auto r = RunConfig::from_yaml_text(std::string("run: r\ndata: {shards: s}\noptim: {min_lr: ") + v + "}\n", "t.yaml");
    ASSERT_FALSE(r.ok()) << v;
    EXPECT_NE(r.status().message().find("optim.min_lr: expected a number"), std::string::npos) << r.status().to_string();
  }
  auto big = RunConfig::from_yaml_text("run: r\ndata: {shards: s}\ntrain: {steps: 99999999999999999999}\n", "t.yaml");
  ASSERT_FALSE(big.ok());
  EXPECT_NE(big.status().message().find("train.steps: expected an integer"), std::string::npos)
      << big.status().to_string();
  auto latin1 = RunConfig::from_yaml_text("run: caf\xe9\ndata: {shards: s}\n", "t.yaml");
  ASSERT_FALSE(latin1.ok());
  EXPECT_EQ(latin1.status().message(), "t.yaml: not UTF-8 text (byte 8)");
  // UTF-8 text whose escapes yaml-cpp decodes to bytes that are not (found by the fuzz check in
  // CI: the error message for a key of the wrong type threw while writing the value).
  for (const char* text : {"run: r\ndata: {shards: s}\ntrain: {steps: \"1\\_\"}\n",
                           "run: r\ndata: {shards: s, \"k\\N\": 1}\n"}) {
    auto escaped = RunConfig::from_yaml_text(text, "t.yaml");
    ASSERT_FALSE(escaped.ok()) << text;
    EXPECT_EQ(escaped.status().code(), StatusCode::kInvalidArgument);
    EXPECT_EQ(escaped.status().message().rfind("t.yaml: line ", 0), 0u) << escaped.status().to_string();
    EXPECT_NE(escaped.status().message().find("not UTF-8 once its escapes are decoded"), std::string::npos)
        << escaped.status().to_string();
  }
}

TEST(Run, ConfigurationErrorsNameTheKey) {
  auto ok = RunConfig::from_yaml_text("run: r\nstage: ata\ndata: {shards: s}\ntrain: {steps: 10}\n", "t.yaml");
  ASSERT_TRUE(ok.ok()) << ok.status().to_string();
  EXPECT_EQ(ok.value().steps, 10);
  auto typo = RunConfig::from_yaml_text("run: r\ndata: {shards: s, horizn: 8}\ntrain: {steps: ten}\n", "t.yaml");
  ASSERT_FALSE(typo.ok());
  EXPECT_NE(typo.status().message().find("data.horizn: unknown key"), std::string::npos) << typo.status().to_string();
  EXPECT_NE(typo.status().message().find("train.steps: expected an integer"), std::string::npos);
  auto target = RunConfig::from_yaml_text("run: r\ndata: {shards: s}\ntrain: {lpg_latent: median}\n", "t.yaml");
  ASSERT_FALSE(target.ok());
  EXPECT_NE(target.status().message().find("train.lpg_latent: expected sample or mean, got 'median'"), std::string::npos)
      << target.status().to_string();
  auto mean = RunConfig::from_yaml_text("run: r\ndata: {shards: s}\ntrain: {lpg_latent: mean}\n", "t.yaml");
  ASSERT_TRUE(mean.ok()) << mean.status().to_string();
  EXPECT_TRUE(mean.value().lpg_on_mean);
  EXPECT_EQ(mean.value().to_json()["train"]["lpg_latent"], "mean");
  EXPECT_FALSE(ok.value().to_json()["train"].contains("lpg_latent"));  // the default leaves fingerprints alone
  auto shift = RunConfig::from_yaml_text("run: r\ndata: {shards: s, image_shift: 10}\n", "t.yaml");
  ASSERT_TRUE(shift.ok()) << shift.status().to_string();
  EXPECT_EQ(shift->data.image_shift, 10);
  EXPECT_EQ(shift->to_json()["data"]["image_shift"], 10);
  EXPECT_FALSE(ok.value().to_json()["data"].contains("image_shift"));
  auto negative = RunConfig::from_yaml_text("run: r\ndata: {shards: s, image_shift: -2}\n", "t.yaml");
  ASSERT_FALSE(negative.ok());
  EXPECT_NE(negative.status().message().find("data.image_shift must be >= 0"), std::string::npos)
      << negative.status().to_string();
  auto lpg = RunConfig::from_yaml_text("run: r\nstage: lpg\ndata: {shards: s}\n", "t.yaml");
  ASSERT_FALSE(lpg.ok());
  EXPECT_NE(lpg.status().message().find("init.ata"), std::string::npos);
  // Resuming with another configuration is refused.
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/shards", {{"a", 4, 20}}, 16, 8, 0).ok());
  RunConfig c = small_run(root + "/run", root + "/shards");
  c.steps = 20;
  ASSERT_TRUE(run_training(c).ok());
  const std::string run_json = shards::read_file(c.run_dir + "/run.json").value();
  const size_t lines = metrics_of(c.run_dir).size();
  c.optim.peak_lr = 1e-2;
  auto r = run_training(c);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("another configuration"), std::string::npos) << r.status().to_string();
  // ... and leaves the run as it was.
  EXPECT_EQ(shards::read_file(c.run_dir + "/run.json").value(), run_json);
  EXPECT_EQ(metrics_of(c.run_dir).size(), lines);
}

// data.shards: a list of roots is one run's data: both roots' subsets are trained on, and
// run.json and the fingerprint (the checkpoints' state.json) name both; a single root is
// still its path.
TEST(Run, SeveralShardRootsAreOneRunsData) {
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/a", {{"a", 4, 20}}, 16, 8, 0).ok());
  ASSERT_TRUE(testing_support::write_window_set(root + "/b", {{"b", 3, 20}}, 16, 8, 0).ok());
  auto one = RunConfig::from_yaml_text("run: r\ndata: {shards: s}\n", "t.yaml");
  ASSERT_TRUE(one.ok()) << one.status().to_string();
  EXPECT_EQ(one->data.shards, std::vector<std::string>{"s"});
  EXPECT_EQ(one->to_json()["data"]["shards"], "s");
  for (const char* bad : {"[]", "[a, [b]]", "{a: b}", "['']"}) {
    auto r = RunConfig::from_yaml_text(std::string("run: r\ndata: {shards: ") + bad + "}\n", "t.yaml");
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_NE(r.status().message().find("data.shards"), std::string::npos) << r.status().to_string();
  }
  auto cfg = RunConfig::from_yaml_text("run: " + root + "/run\ndata: {shards: [" + root + "/a, " + root +
                                           "/b], horizon: 8, val_fraction: 0.2, block_episodes: 8, "
                                           "windows_per_episode: 4}\ntrain: {steps: 6, batch: 4}\n"
                                           "model: {preset: tiny, d: 32, heads: 2, enc_layers: 1, cond_layers: 1, "
                                           "dec_layers: 1, den_layers: 2, dz: 8}\n"
                                           "checkpoint: {every_steps: 6}\nvalidation: {every: 6}\n",
                                       "t.yaml");
  ASSERT_TRUE(cfg.ok()) << cfg.status().to_string();
  const json roots = json::array({root + "/a", root + "/b"});
  EXPECT_EQ(cfg->fingerprint()["data"]["shards"], roots);
  auto r = run_training(*cfg);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  const json run = json::parse(shards::read_file(root + "/run/run.json").value());
  EXPECT_EQ(run["config"]["data"]["shards"], roots);
  EXPECT_EQ(run["data"]["shards"], roots);
  ASSERT_EQ(run["data"]["subsets"].size(), 2u);
  EXPECT_EQ(run["data"]["subsets"][0]["name"], "a");
  EXPECT_EQ(run["data"]["subsets"][1]["name"], "b");
  const json state = json::parse(shards::read_file(root + "/run/step-0000006/state.json").value());
  EXPECT_EQ(state["fingerprint"]["data"]["shards"], roots);
}

}  // namespace
}  // namespace rold::trainer
