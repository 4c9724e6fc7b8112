// The training daemon for every method of the paper's Table 1: the baselines (dp, act, lisa), the
// non-diffusion LPG, the task-aware and obs-agnostic ATA ablations and fine-tuning without
// pre-training, each trained end to end, resumed exactly and loaded for prediction.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/checkpoint_dir.h"
#include "rold/trainer/policy.h"
#include "rold/trainer/run.h"
#include "run_testing.h"
#include "shards/testing.h"

namespace rold::trainer {
namespace {
using nlohmann::json;

using testing_support::metrics_of;

// The daemon tests' small run, a little longer: 80 steps, validation and checkpoints every 40.
RunConfig method_run(const std::string& run_dir, const std::string& shards, const std::string& stage) {
  RunConfig c = testing_support::small_run(run_dir, shards, stage);
  c.steps = 80;
  c.validate_every = 40;
  c.checkpoint_every = 40;
  c.seed = 5;
  return c;
}

// Mean training loss over the first and the last four logged steps.
std::pair<double, double> first_and_last_loss(const std::string& run_dir) {
  std::vector<double> l;
  for (const auto& j : metrics_of(run_dir))
    if (j.contains("loss")) l.push_back(j["loss"].get<double>());
  if (l.size() < 8) return {0, 0};
  double a = 0, b = 0;
  for (int i = 0; i < 4; ++i) a += l[i] / 4, b += l[l.size() - 1 - i] / 4;
  return {a, b};
}

// The model of a finished run predicts finite actions through the Policy, as eval and the
// server use it.
void expect_predicts(const std::string& model_file, ModelKind kind, int S) {
  auto m = load_model(model_file);
  ASSERT_TRUE(m.ok()) << m.status().to_string();
  const ModelConfig& c = m.value()->config();
  EXPECT_EQ(c.kind, kind);
  EXPECT_EQ(c.S, S);
  const int B = 2;
  std::vector<float> img(size_t(B) * c.n_img * c.F, 0.1f), state(size_t(B) * std::max(1, c.S), 0.2f),
      lang(size_t(B) * c.T, 0.f), out(size_t(B) * c.h * c.A, NAN);
  lang[0] = lang[c.T + 1] = 1;
  Inputs<float> in;
  in.B = B;
  in.img = img.data();
  in.state = c.S > 0 ? state.data() : nullptr;
  in.lang = lang.data();
  SampleOptions so;
  so.steps = 10;
  auto r = predict_actions(*m.value(), in, so, out.data());
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  for (float v : out) ASSERT_TRUE(std::isfinite(v));
}

// The one phase of a baseline stage.
ModelKind baseline_kind(const std::string& stage) {
  return RunConfig{.stage = stage}.phases().front().kind;
}

struct Data {
  shards::testing::ScratchDir dir;
  std::string root = dir.path(), oxe = root + "/oxe", down = root + "/down";
  Data() {
    EXPECT_TRUE(testing_support::write_window_set(oxe, {{"a", 6, 30}, {"b", 6, 24}}, 16, 8, 0).ok());
    EXPECT_TRUE(testing_support::write_window_set(down, {{"lift", 6, 30}}, 16, 8, 5, /*downstream=*/true).ok());
  }
};

TEST(RunMethods, TheBaselinesTrainLearnAndPredict) {
  Data d;
  for (const char* stage : {"dp", "act", "lisa"}) {
    SCOPED_TRACE(stage);
    RunConfig c = method_run(d.root + "/" + stage, d.oxe, stage);
    auto r = run_training(c);
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    EXPECT_TRUE(r.value().finished);
    const auto [first, last] = first_and_last_loss(c.run_dir);
    std::printf("%s: training loss %.4g -> %.4g\n", stage, first, last);
    EXPECT_LT(last, 0.7 * first);
    const ModelKind kind = baseline_kind(stage);
    EXPECT_TRUE(std::filesystem::exists(c.run_dir + "/" + best_pointer_name(kind)));
    expect_predicts(r.value().last_checkpoint + "/model.safetensors", kind, 0);
    // act is a CVAE: its metrics carry the reconstruction and KL terms, as the ATA's; lisa's
    // its VQ terms and the codebook's usage.
    const json m0 = metrics_of(c.run_dir).front();
    EXPECT_EQ(m0.contains("kl"), kind == ModelKind::kAct) << m0.dump();
    for (const char* k : {"mse", "codebook", "commitment", "ce", "code_accuracy", "codes_used", "perplexity"})
      EXPECT_EQ(m0.contains(k), kind == ModelKind::kLisa || (kind == ModelKind::kAct && k == std::string("mse")))
          << k << ": " << m0.dump();
    if (kind == ModelKind::kLisa) {
      const json last = metrics_of(c.run_dir)[metrics_of(c.run_dir).size() - 2];  // the last step's, before val
      std::printf("lisa: codes used %d -> %d of 32 (perplexity %.2f -> %.2f), code accuracy %.2f -> %.2f\n",
                  m0["codes_used"].get<int>(), last["codes_used"].get<int>(), m0["perplexity"].get<double>(),
                  last["perplexity"].get<double>(), m0["code_accuracy"].get<double>(),
                  last["code_accuracy"].get<double>());
      EXPECT_GE(m0["codes_used"].get<int>(), 1);
      EXPECT_LE(m0["codes_used"].get<int>(), 16) << "a batch of 16 uses 16 codes at most";
      EXPECT_GE(last["perplexity"].get<double>(), 1.0);
    }
  }
}

TEST(RunMethods, BaselinesResumeExactly) {
  Data d;
  for (const char* stage : {"dp", "act", "lisa"}) {
    SCOPED_TRACE(stage);
    RunConfig full = method_run(d.root + "/full-" + stage, d.oxe, stage);
    full.threads = 2;
    auto a = run_training(full);
    ASSERT_TRUE(a.ok()) << a.status().to_string();
    RunConfig part = method_run(d.root + "/part-" + stage, d.oxe, stage);
    part.threads = 2;
    part.stop_after = 53;
    ASSERT_TRUE(run_training(part).ok());
    part.stop_after = -1;
    auto b = run_training(part);
    ASSERT_TRUE(b.ok()) << b.status().to_string();
    EXPECT_TRUE(b.value().resumed);
    const auto ma = metrics_of(full.run_dir), mb = metrics_of(part.run_dir);
    ASSERT_EQ(ma.size(), mb.size());
    for (size_t i = 0; i < ma.size(); ++i) EXPECT_EQ(ma[i].dump(), mb[i].dump()) << "line " << i;
    EXPECT_TRUE(shards::read_file(a.value().last_checkpoint + "/model.safetensors").value() ==
                shards::read_file(b.value().last_checkpoint + "/model.safetensors").value());
  }
}

TEST(RunMethods, BaselinesFinetuneFromTheirPretrainingWithTheStateToken) {
  Data d;
  for (const char* stage : {"dp", "act", "lisa"}) {
    SCOPED_TRACE(stage);
    RunConfig pre = method_run(d.root + "/pre-" + stage, d.oxe, stage);
    pre.steps = 20;
    ASSERT_TRUE(run_training(pre).ok());
    RunConfig ft = method_run(d.root + "/ft-" + stage, d.down, stage);
    ft.steps = 20;
    ft.data.use_state = true;
    ft.init_model = pre.run_dir;
    std::vector<std::string> log;
    auto r = run_training(ft, {.log = [&](const std::string& s) { log.push_back(s); }});
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    bool said = false;
    for (const auto& l : log)
      said |= l.find("new parameters: low_dim_emb.weight low_dim_emb.bias") != std::string::npos;
    EXPECT_TRUE(said);
    const ModelKind kind = baseline_kind(stage);
    expect_predicts(r.value().last_checkpoint + "/model.safetensors", kind, 5);
    // A pre-trained model of another size is refused with the tensors that do not fit.
    RunConfig bad = ft;
    bad.run_dir = d.root + "/ft-bad-" + stage;
    bad.model["d"] = 64;
    auto rb = run_training(bad);
    ASSERT_FALSE(rb.ok());
    EXPECT_NE(rb.status().message().find("does not fit"), std::string::npos) << rb.status().to_string();
  }
}

// The ablations of the paper's Table 1: each ATA variant pre-trained, its LPG on top, both
// fine-tuned, and the fine-tuned policy predicting.
TEST(RunMethods, TheAblationsPretrainAndFinetune) {
  Data d;
  struct Variant {
    const char* name;
    json model;
    ModelKind lpg_kind;
  };
  const std::vector<Variant> variants = {{"task_aware", {{"task_aware", true}}, ModelKind::kLpg},
                                         {"obs_agnostic", {{"obs_agnostic", true}}, ModelKind::kLpg},
                                         {"regress", json::object(), ModelKind::kLpgRegress}};
  for (const auto& v : variants) {
    SCOPED_TRACE(v.name);
    auto cfg = [&](const std::string& name, const std::string& shards, const std::string& stage) {
      RunConfig c = method_run(d.root + "/" + v.name + "-" + name, shards, stage);
      for (const auto& [k, x] : v.model.items()) c.model[k] = x;
      c.lpg_kind = v.lpg_kind;
      c.steps = 40;
      return c;
    };
    RunConfig ata = cfg("ata", d.oxe, "ata");
    auto ra = run_training(ata);
    ASSERT_TRUE(ra.ok()) << ra.status().to_string();
    RunConfig lpg = cfg("lpg", d.oxe, "lpg");
    lpg.init_ata = ata.run_dir;
    auto rl = run_training(lpg);
    ASSERT_TRUE(rl.ok()) << rl.status().to_string();
    const auto [first, last] = first_and_last_loss(lpg.run_dir);
    EXPECT_LT(last, first);
    auto lm = load_model(rl.value().last_checkpoint + "/model.safetensors").value();
    EXPECT_EQ(lm->config().kind, v.lpg_kind);
    EXPECT_EQ(lm->config().task_aware, v.model.contains("task_aware"));
    EXPECT_EQ(lm->config().obs_agnostic, v.model.contains("obs_agnostic"));
    RunConfig ft = cfg("ft", d.down, "finetune");
    ft.data.use_state = true;
    ft.init_ata = ata.run_dir;
    ft.init_lpg = lpg.run_dir;
    ft.steps = 20;
    auto rf = run_training(ft);
    ASSERT_TRUE(rf.ok()) << rf.status().to_string();
    EXPECT_TRUE(rf.value().finished);
    expect_predicts(rf.value().last_checkpoint + "/model.safetensors", v.lpg_kind, 5);
  }
}

TEST(RunMethods, FinetuneWithoutPretrainingStartsFromRandomInitialisation) {
  Data d;
  RunConfig ft = method_run(d.root + "/scratch", d.down, "finetune");
  ft.data.use_state = true;
  ft.init_ata = ft.init_lpg = kInitNone;
  ft.steps = 20;
  std::vector<std::string> log;
  auto r = run_training(ft, {.log = [&](const std::string& s) { log.push_back(s); }});
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_TRUE(r.value().finished);
  EXPECT_EQ(r.value().step, 40);
  int said = 0;
  for (const auto& l : log) said += l.find("random initialisation") != std::string::npos;
  EXPECT_EQ(said, 2);  // the ATA phase and the LPG's trunk
  expect_predicts(r.value().last_checkpoint + "/model.safetensors", ModelKind::kLpg, 5);
}

TEST(RunMethods, ConfigurationOfTheMethodsIsChecked) {
  auto parse = [](const std::string& y) {
    return RunConfig::from_yaml_text("run: r\ndata: {shards: s}\n" + y, "m.yaml");
  };
  auto dp = parse("stage: dp\n");
  ASSERT_TRUE(dp.ok()) << dp.status().to_string();
  ASSERT_EQ(dp.value().phases().size(), 1u);
  EXPECT_EQ(dp.value().phases()[0].kind, ModelKind::kDp);
  auto rg = parse("stage: finetune\nlpg_kind: lpg_regress\ninit: {ata: none, lpg: none}\n");
  ASSERT_TRUE(rg.ok()) << rg.status().to_string();
  ASSERT_EQ(rg.value().phases().size(), 2u);
  EXPECT_EQ(rg.value().phases()[1].kind, ModelKind::kLpgRegress);
  EXPECT_EQ(rg.value().to_json().value("lpg_kind", ""), "lpg_regress");
  auto bad_kind = parse("stage: lpg\nlpg_kind: dp\ninit: {ata: x}\n");
  ASSERT_FALSE(bad_kind.ok());
  EXPECT_NE(bad_kind.status().message().find("lpg_kind: expected lpg or lpg_regress, got 'dp'"), std::string::npos)
      << bad_kind.status().to_string();
  auto half = parse("stage: finetune\ninit: {ata: none, lpg: some/run}\n");
  ASSERT_FALSE(half.ok());
  EXPECT_NE(half.status().message().find("'none' is for both or neither"), std::string::npos);
  auto model_on_ata = parse("stage: ata\ninit: {model: some/run}\n");
  ASSERT_FALSE(model_on_ata.ok());
  EXPECT_NE(model_on_ata.status().message().find("init.model: only for stages dp, act and lisa"), std::string::npos);
  auto stage = parse("stage: vq\n");
  ASSERT_FALSE(stage.ok());
  EXPECT_NE(stage.status().message().find("is not ata, lpg, finetune, dp, act or lisa"), std::string::npos);
  auto lisa = parse("stage: lisa\ninit: {model: some/run}\n");
  ASSERT_TRUE(lisa.ok()) << lisa.status().to_string();
  EXPECT_EQ(lisa.value().phases()[0].kind, ModelKind::kLisa);
  EXPECT_FALSE(parse("stage: lisa\ninit: {ata: some/run}\n").ok());
  // The first stages' fingerprints carry none of the new keys (their runs resume as before).
  auto ata = parse("stage: ata\n");
  ASSERT_TRUE(ata.ok());
  EXPECT_FALSE(ata.value().fingerprint().contains("lpg_kind"));
  EXPECT_FALSE(ata.value().fingerprint()["init"].contains("model"));
}

TEST(RunMethods, ModelsThatReadTheInstructionRefuseDataWithout) {
  shards::testing::ScratchDir dir;
  const std::string root = dir.path();
  ASSERT_TRUE(testing_support::write_window_set(root + "/s", {{"a", 6, 30}}, 16, /*E=*/0, 0).ok());
  for (const std::string stage : {"dp", "lisa"}) {
    RunConfig c = method_run(root + "/" + stage, root + "/s", stage);
    auto r = run_training(c);
    ASSERT_FALSE(r.ok());
    const std::string want =
        "the " + stage + (stage == "lisa" ? " (task-aware)" : "") + " model needs instruction embeddings";
    EXPECT_NE(r.status().message().find(want), std::string::npos) << r.status().to_string();
  }
}

}  // namespace
}  // namespace rold::trainer
