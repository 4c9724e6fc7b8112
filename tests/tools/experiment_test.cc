// rold experiment's pure parts: the configuration, --only, the Wilson interval and the table.
#include "rold/experiment/experiment.h"

#include <gtest/gtest.h>

#include <unistd.h>
#include <algorithm>
#include <cmath>
#include <filesystem>

#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"
#include "trainer/run_testing.h"

namespace rold::experiment {
namespace {
using nlohmann::json;

constexpr const char* kConfig = R"(
name: t
methods: [rold, rold_scratch, dp]
tasks: [lift, can]
data: [ph, mh]
seeds: [1, 2]
eval: {episodes: 20, max_steps: 400}
)";

TEST(Experiment, ConfigurationIsReadAndChecked) {
  auto c = ExperimentConfig::from_yaml_text(kConfig, "t.yaml");
  ASSERT_TRUE(c.ok()) << c.status().to_string();
  EXPECT_EQ(c->methods.size(), 3u);
  EXPECT_EQ(c->seeds, (std::vector<uint64_t>{1, 2}));
  EXPECT_EQ(c->eval.episodes, 20);
  EXPECT_EQ(c->eval.max_steps, 400);
  EXPECT_EQ(c->demos_ph, 200);  // robomimic's counts by default
  EXPECT_EQ(c->demos_mh, 300);
  EXPECT_TRUE(c->multi_task);
  EXPECT_EQ(c->image_shift, 0);
  auto shifted = ExperimentConfig::from_yaml_text(std::string(kConfig) + "image_shift: 10\n", "s.yaml");
  ASSERT_TRUE(shifted.ok()) << shifted.status().to_string();
  EXPECT_EQ(shifted->image_shift, 10);
  auto bad = ExperimentConfig::from_yaml_text(
      "methods: [rold, vq_bet]\ntasks: [lift, fly]\ndata: [ph, xh]\neval: {episodez: 3}\n", "b.yaml");
  ASSERT_FALSE(bad.ok());
  const std::string m = bad.status().message();
  EXPECT_NE(m.find("unknown method 'vq_bet'"), std::string::npos) << m;
  EXPECT_NE(m.find("unknown downstream task 'fly'"), std::string::npos) << m;
  EXPECT_NE(m.find("expected ph or mh, got 'xh'"), std::string::npos) << m;
  EXPECT_NE(m.find("eval.episodez: unknown key"), std::string::npos) << m;
}

// The committed configurations are valid, and the tables' denoisers predict x0 in both phases
// (docs/experiments.md point 7); a pre-training and a fine-tuning that disagree are refused.
TEST(Experiment, TheCommittedConfigurationsAreValid) {
  const std::string dir = std::string(ROLD_TEST_SOURCE_DIR) + "/configs/experiments/";
  std::vector<std::string> names;  // every committed one, so a new configuration is checked too
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (e.path().extension() == ".yaml") names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  ASSERT_GE(names.size(), 5u);
  for (const std::string& f : names) {
    auto c = ExperimentConfig::from_yaml(dir + f);
    ASSERT_TRUE(c.ok()) << f << ": " << c.status().to_string();
    if (f.starts_with("table1") || f.starts_with("lift-")) {
      EXPECT_EQ(c->pretrain.prediction, "sample") << f;
      EXPECT_EQ(c->finetune.prediction, "sample") << f;
    }
  }
  auto bad = ExperimentConfig::from_yaml_text(std::string(kConfig) + "pretrain: {prediction: sample}\n", "p.yaml");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("finetune.prediction: must be pretrain's ('sample'), got 'epsilon'"),
            std::string::npos)
      << bad.status().message();
  auto unknown = ExperimentConfig::from_yaml_text(
      std::string(kConfig) + "pretrain: {prediction: x0}\nfinetune: {prediction: x0}\n", "u.yaml");
  ASSERT_FALSE(unknown.ok());
  EXPECT_NE(unknown.status().message().find("prediction must be epsilon, sample or v_prediction, got 'x0'"),
            std::string::npos)
      << unknown.status().message();
}

TEST(Experiment, TheSpeedStudyNamesItsSamplers) {
  auto s = parse_sampler_spec("ddim-250");
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->first, trainer::Sampler::kDdim);
  EXPECT_EQ(s->second, 250);
  EXPECT_EQ(parse_sampler_spec("ddpm")->second, 1000);
  EXPECT_EQ(parse_sampler_spec("ode")->first, trainer::Sampler::kOde);
  EXPECT_EQ(parse_sampler_spec("dpm2m-20")->second, 20);
  EXPECT_FALSE(parse_sampler_spec("ddpm-10").ok());
  EXPECT_FALSE(parse_sampler_spec("ddim-x").ok());
  EXPECT_FALSE(parse_sampler_spec("euler").ok());
  auto c = ExperimentConfig::from_yaml_text(std::string(kConfig) + "speed: {task: lift, samplers: [ddim-50, ode]}\n",
                                            "t.yaml");
  ASSERT_TRUE(c.ok()) << c.status().to_string();
  const std::vector<json> runs = {
      {{"row", "dp"}, {"sampler", "ddim-50"}, {"ms_per_chunk", 12.5}, {"successes", 3}, {"episodes", 20}},
      {{"row", "rold"}, {"sampler", "ddim-50"}, {"ms_per_chunk", 4.25}, {"successes", 9}, {"episodes", 20}}};
  const std::string md = speed_markdown(c.value(), runs);
  EXPECT_NE(md.find("| ddim-50 | 0.0125 | 3/20 | 0.0043 | 9/20 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| ode | - | - | - | - |"), std::string::npos) << md;
  auto bad =
      ExperimentConfig::from_yaml_text(std::string(kConfig) + "speed: {task: drawer, samplers: [ddpm-5]}\n", "t.yaml");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("speed.task: 'drawer' is not one of the configured tasks"), std::string::npos)
      << bad.status().message();
  EXPECT_NE(bad.status().message().find("speed.samplers"), std::string::npos);
}

TEST(Experiment, OnlySelectsCells) {
  auto c = ExperimentConfig::from_yaml_text(kConfig, "t.yaml").value();
  auto s = parse_selection("dp:lift", c);
  ASSERT_TRUE(s.ok()) << s.status().to_string();
  EXPECT_TRUE(s->matches("dp", "lift", "ph"));
  EXPECT_TRUE(s->matches("dp", "lift", "mh"));
  EXPECT_FALSE(s->matches("dp", "can", "ph"));
  EXPECT_FALSE(s->matches("rold", "lift", "ph"));
  EXPECT_TRUE(parse_selection("", c)->matches("rold", "can", "mh"));
  EXPECT_FALSE(parse_selection("act", c).ok());
  EXPECT_FALSE(parse_selection("dp:drawer", c).ok());
  EXPECT_FALSE(parse_selection("dp:lift:ph:x", c).ok());
}

TEST(Experiment, TheHorizonStudyIsCheckedAndTabulated) {
  auto c = ExperimentConfig::from_yaml_text(std::string(kConfig) + "horizon_study: {horizons: [4, 16], data: ph}\n",
                                            "t.yaml");
  ASSERT_TRUE(c.ok()) << c.status().to_string();
  EXPECT_EQ(c->horizon_study.tasks, c->tasks);  // the configuration's tasks by default
  EXPECT_EQ(c->horizon_study.method, "rold");
  auto bad = ExperimentConfig::from_yaml_text(
      std::string(kConfig) + "horizon_study: {horizons: [1, 8], method: dp, tasks: [drawer], windows: 10}\n", "t.yaml");
  ASSERT_FALSE(bad.ok());
  const std::string m = bad.status().message();
  EXPECT_NE(m.find("expected h in [2, 64], got 1"), std::string::npos) << m;
  EXPECT_NE(m.find("'dp' has no action autoencoder"), std::string::npos) << m;
  EXPECT_NE(m.find("horizon_study.tasks: 'drawer' is not one of the configured tasks"), std::string::npos) << m;
  EXPECT_NE(m.find("horizon_study.windows"), std::string::npos) << m;
  // h = 4: both tasks; h = 16 (the table's): one task only, so no average.
  const std::vector<json> cells = {
      {{"horizon", 4}, {"task", "lift"}, {"successes", 10}, {"episodes", 20}, {"success_rate", 0.5}},
      {{"horizon", 4}, {"task", "can"}, {"successes", 0}, {"episodes", 20}, {"success_rate", 0.0}},
      {{"horizon", 16}, {"task", "lift"}, {"successes", 20}, {"episodes", 20}, {"success_rate", 1.0}}};
  const std::vector<json> latents = {{{"h", 4}, {"windows", 300}, {"knn_skill_agreement", 0.8125}}};
  const std::string md = horizon_markdown(c.value(), cells, latents);
  EXPECT_NE(md.find("| h | lift | can | avg | latents: 10-NN same skill |"), std::string::npos) << md;
  EXPECT_NE(md.find("| 4 | 0.50 [0.30, 0.70] | 0.00 [0.00, 0.16] | 0.25 [0.14, 0.40] | 0.812 (300) |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("| 16 | 1.00 [0.84, 1.00] | - | - | - |"), std::string::npos) << md;
}

// The horizon study draws a policy's latents from the windows it was fine-tuned on: for a
// policy of every camera (data.all_views, n_img = 2), every view's feature; a shard set that
// gives fewer views is refused (before: one view was read where the model reads two).
TEST(Experiment, HorizonLatentsOfAPolicyOfEveryViewReadEveryView) {
  namespace fs = std::filesystem;
  const std::string root = (fs::temp_directory_path() / ("rold-hl-" + std::to_string(getpid()))).string();
  fs::remove_all(root);
  using trainer::testing_support::write_window_set;
  ASSERT_TRUE(write_window_set(root + "/two", {{.name = "a", .episodes = 12, .steps = 30, .skill = "lift", .views = 2}}, 8, 4, 3).ok());
  ASSERT_TRUE(write_window_set(root + "/one", {{.name = "a", .episodes = 12, .steps = 30, .skill = "lift"}}, 8, 4, 3).ok());
  auto mc = trainer::ModelConfig::preset_config("tiny", trainer::ModelKind::kAta).value();
  mc.d = 32;
  mc.heads = 2;
  mc.enc_layers = mc.cond_layers = mc.dec_layers = mc.den_layers = 1;
  mc.dz = 8;
  mc.h = 8;
  mc.F = 8;
  mc.T = 4;
  mc.n_img = 2;
  mc.S = 3;
  auto model = trainer::Model<float>::create(mc, 3);
  ASSERT_TRUE(model.ok()) << model.status().to_string();
  ASSERT_TRUE(trainer::save_model(root + "/model.safetensors", *model.value()).ok());
  HorizonLatentsRequest r;
  r.policy = root + "/model.safetensors";
  r.policy_name = "rold";
  r.shards = root + "/two";
  r.h = 8;
  r.windows = 120;
  r.threads = 1;
  r.prefix = root + "/latents";
  auto got = horizon_latents(r);
  ASSERT_TRUE(got.ok()) << got.status().to_string();
  EXPECT_EQ(got.value()["windows"], 120);
  EXPECT_TRUE(fs::exists(root + "/latents.csv"));
  r.shards = root + "/one";
  auto one = horizon_latents(r);
  ASSERT_FALSE(one.ok());
  EXPECT_NE(one.status().message().find("reads 2 image feature(s) of 8 values, and " + root + "/one gives 1 of 8"),
            std::string::npos)
      << one.status().to_string();
  fs::remove_all(root);
}

TEST(Experiment, NeighbourAgreementMeasuresClustersBySkill) {
  // Two tight clusters far apart: every neighbour shares the label; labels alternating inside
  // each cluster: about half do.
  std::vector<float> z;
  std::vector<std::string> by_cluster, alternating;
  for (int i = 0; i < 40; ++i) {
    const float c = i < 20 ? 0.f : 100.f;
    z.push_back(c + 0.01f * float(i % 20));
    z.push_back(c - 0.02f * float(i % 7));
    by_cluster.push_back(i < 20 ? "lift" : "open_drawer");
    alternating.push_back(i % 2 ? "lift" : "open_drawer");
  }
  EXPECT_DOUBLE_EQ(knn_label_agreement(z, 40, 2, by_cluster, 5, 1), 1.0);
  const double a = knn_label_agreement(z, 40, 2, alternating, 5, 1);
  EXPECT_GT(a, 0.2);
  EXPECT_LT(a, 0.8);
}

TEST(Experiment, WilsonIntervalsAreRightForTheCounts) {
  // Reference values (Wilson score, z = 1.96), e.g. statsmodels proportion_confint(method="wilson").
  auto [lo, hi] = wilson_interval(10, 20);
  EXPECT_NEAR(lo, 0.2993, 1e-4);
  EXPECT_NEAR(hi, 0.7007, 1e-4);
  std::tie(lo, hi) = wilson_interval(0, 50);
  EXPECT_DOUBLE_EQ(lo, 0.0);
  EXPECT_NEAR(hi, 0.0714, 1e-4);
  std::tie(lo, hi) = wilson_interval(50, 50);
  EXPECT_NEAR(lo, 0.9286, 1e-4);
  EXPECT_DOUBLE_EQ(hi, 1.0);
  std::tie(lo, hi) = wilson_interval(37, 50);
  EXPECT_NEAR(lo, 0.6045, 1e-4);
  EXPECT_NEAR(hi, 0.8413, 1e-4);
}

TEST(Experiment, TheTableAveragesQualitiesAndSeedsAndMarksTheBest) {
  auto c = ExperimentConfig::from_yaml_text(kConfig, "t.yaml").value();
  std::vector<json> cells;
  auto cell = [&](const std::string& row, const std::string& task, const std::string& data, int k) {
    cells.push_back(
        {{"row", row}, {"task", task}, {"data", data}, {"successes", k}, {"episodes", 20}, {"success_rate", k / 20.0}});
  };
  cell("rold", "lift", "ph", 20);
  cell("rold", "lift", "mh", 10);
  cell("rold", "can", "ph", 8);
  cell("rold", "can", "mh", 6);
  cell("dp", "lift", "ph", 12);
  cell("dp", "lift", "mh", 12);  // dp has no can cell: no average
  const json t = summary_table(c, cells);
  EXPECT_DOUBLE_EQ(t["rold"]["lift"], 0.75);
  EXPECT_DOUBLE_EQ(t["rold"]["can"], 0.35);
  EXPECT_DOUBLE_EQ(t["rold"]["avg"], 0.55);
  EXPECT_DOUBLE_EQ(t["dp"]["lift"], 0.6);
  EXPECT_FALSE(t["dp"].contains("avg"));
  EXPECT_FALSE(t.contains("rold_scratch"));
  const std::string md = table_markdown(c, cells);
  EXPECT_NE(md.find("| method | lift | can | avg |"), std::string::npos) << md;
  // pooled: lift 30/40 -> [0.598, 0.858], can 14/40 -> [0.221, 0.505], all 44/80 -> [0.441, 0.654]
  EXPECT_NE(md.find("| RoLD | **0.75** [0.60, 0.86] | **0.35** [0.22, 0.50] | **0.55** [0.44, 0.65] |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("| DP | 0.60 [0.45, 0.74] | - | - |"), std::string::npos) << md;  // 24/40
  EXPECT_NE(md.find("| RoLD w/o pre-training | - | - | - |"), std::string::npos) << md;
  EXPECT_EQ(md.find("| parameters |"), std::string::npos) << "no cell counted its parameters";
  cells[0]["parameters"] = 4257463;
  cells[4]["parameters"] = 1374447;
  cells[5]["parameters"] = 1374447;
  const std::string withp = table_markdown(c, cells);
  EXPECT_NE(withp.find("| method | parameters | of RoLD's |"), std::string::npos) << withp;
  EXPECT_NE(withp.find("| RoLD | 4.26 M | 1.00 |"), std::string::npos) << withp;
  EXPECT_NE(withp.find("| DP | 1.37 M | 0.32 (unequal) |"), std::string::npos) << withp;
  cells[4]["parameters"] = 4000000;  // within 10%: not marked
  EXPECT_NE(table_markdown(c, cells).find("| DP | 4.00 M | 0.94 |"), std::string::npos);

  // The plots: the rates, and the gain from pre-training where both rows have cells.
  const std::string dir =
      std::filesystem::temp_directory_path() / ("rold_experiment_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  ASSERT_TRUE(write_plots(c, cells, dir).ok());
  EXPECT_GT(std::filesystem::file_size(dir + "/table.png"), 5000u);
  EXPECT_FALSE(std::filesystem::exists(dir + "/pretrain_gain.png"));  // no rold_scratch cells yet
  cell("rold_scratch", "lift", "ph", 4);
  ASSERT_TRUE(write_plots(c, cells, dir).ok());
  EXPECT_GT(std::filesystem::file_size(dir + "/pretrain_gain.png"), 5000u);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace rold::experiment
