// The scripted experts solve their tasks at a high rate with low noise, success is read
// from the state (holding still does not succeed), and a seed fixes everything.
#include <cmath>
#include <set>

#include <gtest/gtest.h>

#include "rold/sim/robomimic.h"
#include "rold/sim/rollout.h"

namespace rold::sim {
namespace {

EnvConfig config_for(const std::string& robot, TaskFamily task) {
  EnvConfig c;
  c.embodiment = robot;
  c.task = task;
  c.action = default_action_spec(*find_embodiment(robot).value());
  return c;
}

double expert_rate(const EnvConfig& cfg, int episodes, double sigma = 0.05) {
  auto env = Env::create(cfg);
  EXPECT_TRUE(env.ok()) << env.status().to_string();
  if (!env.ok()) return 0;
  ExpertNoise noise;
  noise.sigma = sigma;
  auto s = expert_success(**env, episodes, 1234, noise);
  EXPECT_TRUE(s.ok());
  return s.ok() ? s->rate() : 0.0;
}

// The downstream suite, exactly as `rold sim rollout --task T --policy expert --episodes 50`.
class DownstreamExpert : public ::testing::TestWithParam<std::string> {};
TEST_P(DownstreamExpert, SucceedsOn95PercentOf50Episodes) {
  auto cfg = downstream_env_config(GetParam(), false);
  ASSERT_TRUE(cfg.ok());
  EXPECT_GE(expert_rate(*cfg, 50), 0.95);
}
INSTANTIATE_TEST_SUITE_P(Tasks, DownstreamExpert, ::testing::Values("lift", "can", "insertion", "button", "drawer"));

// The suite's tasks after the first five (square, assembly, hammer, bin), with the PH demos'
// noise (write_downstream), 20 seeded episodes each: at most one failure. 100 episodes are in
// docs/sim.md (`rold sim rollout --task T --episodes 100 --noise 0.04 --rot-noise 0.01`).
class DownstreamExpertPh : public ::testing::TestWithParam<std::string> {};
TEST_P(DownstreamExpertPh, SucceedsOn19Of20Episodes) {
  auto cfg = downstream_env_config(GetParam(), false);
  ASSERT_TRUE(cfg.ok());
  auto env = Env::create(*cfg);
  ASSERT_TRUE(env.ok()) << env.status().to_string();
  auto s = expert_success(**env, 20, 1234, ExpertNoise{0.04, 0.0, 0.01});
  ASSERT_TRUE(s.ok());
  EXPECT_GE(s->successes, 19) << GetParam();
  EXPECT_LT(s->mean_steps, 0.6 * (*env)->max_steps()) << GetParam() << ": the expert needs most of the time limit";
}
// The same seed gives the same episode (actions, physics states, instruction), another seed
// another scene, and a reset of the same env really resets.
TEST_P(DownstreamExpertPh, SameSeedSameTrajectory) {
  auto cfg = downstream_env_config(GetParam(), false);
  ASSERT_TRUE(cfg.ok());
  auto a = Env::create(*cfg);
  auto b = Env::create(*cfg);
  ASSERT_TRUE(a.ok() && b.ok());
  RolloutOptions ro;
  ro.keep_states = true;
  ro.noise = {0.04, 0.0, 0.01};
  auto ra = run_expert_episode(**a, 77, ro);
  auto rb = run_expert_episode(**b, 77, ro);
  ASSERT_TRUE(ra.ok() && rb.ok());
  EXPECT_EQ(ra->actions, rb->actions);
  EXPECT_EQ(ra->states, rb->states);
  EXPECT_EQ(ra->instruction, rb->instruction);
  EXPECT_EQ(ra->observations.back().low_dim, rb->observations.back().low_dim);
  auto rc = run_expert_episode(**a, 78, ro);
  ASSERT_TRUE(rc.ok());
  EXPECT_NE(ra->states.front(), rc->states.front());
  EXPECT_NE(ra->observations.front().low_dim.at("object"), rc->observations.front().low_dim.at("object"));
  auto rd = run_expert_episode(**a, 77, ro);
  ASSERT_TRUE(rd.ok());
  EXPECT_EQ(ra->states, rd->states);
}
// Success is the task's rule on the true state, which the `object` observation also reports:
// after the expert's episode, the object state satisfies the rule (and not at reset).
TEST_P(DownstreamExpertPh, ObjectStateShowsTheSuccess) {
  const std::string task = GetParam();
  auto cfg = downstream_env_config(task, false);
  ASSERT_TRUE(cfg.ok());
  auto env = Env::create(*cfg);
  ASSERT_TRUE(env.ok());
  auto rule = [&](const std::vector<double>& o) {
    if (task == "square")  // nut xyz, quat, peg xyz: the nut's centre over the peg, low
      return std::fabs(o[0] - o[7]) < 0.015 && std::fabs(o[1] - o[8]) < 0.015 && o[2] < 0.03;
    if (task == "assembly")
      return std::hypot(o[0] - o[7], o[1] - o[8]) < 0.016 && o[2] < 0.03;
    if (task == "hammer")  // hammer xyz, quat, nail head xyz, depth
      return o[10] >= 0.03;
    if (task == "bin")  // block xyz, quat, target bin xyz: inside the bin, below its rim
      return std::fabs(o[0] - o[7]) < 0.08 && std::fabs(o[1] - o[8]) < 0.08 && o[2] < 0.04;
    ADD_FAILURE() << "no rule for " << task;
    return false;
  };
  for (uint64_t seed : {5u, 6u}) {
    auto o = (*env)->reset(seed);
    ASSERT_TRUE(o.ok());
    EXPECT_FALSE(rule(o->low_dim.at("object"))) << task << " seed " << seed;
    Rng rng(seed);
    std::vector<double> last;
    while (!(*env)->done() && !(*env)->success()) {
      auto next = (*env)->step((*env)->expert_action(ExpertNoise{0.04, 0.0, 0.01}, rng, nullptr));
      ASSERT_TRUE(next.ok());
      last = next->low_dim.at("object");
    }
    ASSERT_TRUE((*env)->success()) << task << " seed " << seed;
    EXPECT_TRUE(rule(last)) << task << " seed " << seed;
  }
}
INSTANTIATE_TEST_SUITE_P(Tasks, DownstreamExpertPh, ::testing::Values("square", "assembly", "hammer", "bin"));

// Every task family's expert on one of the embodiments that use it, 50 seeded episodes (all
// pairs: docs/sim.md).
struct RobotTask {
  std::string robot;
  TaskFamily task;
};
class FamilyExpert : public ::testing::TestWithParam<RobotTask> {};
TEST_P(FamilyExpert, SucceedsOn95PercentOf50Episodes) {
  const RobotTask& p = GetParam();
  EXPECT_GE(expert_rate(config_for(p.robot, p.task), 50), 0.95) << p.robot << " " << task_family_name(p.task);
}
INSTANTIATE_TEST_SUITE_P(
    Families, FamilyExpert,
    ::testing::Values(RobotTask{"sim_panda", TaskFamily::kReach}, RobotTask{"sim_panda", TaskFamily::kPush},
                      RobotTask{"sim_panda", TaskFamily::kPickPlace}, RobotTask{"sim_panda", TaskFamily::kStack},
                      RobotTask{"sim_panda", TaskFamily::kOpenDoor}, RobotTask{"sim_jaco", TaskFamily::kLift},
                      RobotTask{"sim_widowx", TaskFamily::kOpenDrawer}, RobotTask{"sim_xarm", TaskFamily::kPressButton},
                      RobotTask{"sim_sawyer", TaskFamily::kInsertion}, RobotTask{"sim_pusher", TaskFamily::kPush},
                      RobotTask{"sim_stretch_base", TaskFamily::kNavigate},
                      RobotTask{"sim_aloha", TaskFamily::kBimanualLift}),
    [](const ::testing::TestParamInfo<RobotTask>& i) {
      return i.param.robot.substr(4) + "_" + task_family_name(i.param.task);
    });

TEST(SimSuccess, HoldingStillNeverSucceeds) {
  for (TaskFamily t : all_task_families()) {
    std::string robot = "sim_panda";
    if (t == TaskFamily::kNavigate) robot = "sim_stretch_base";
    if (t == TaskFamily::kBimanualLift) robot = "sim_aloha";
    auto env = Env::create(config_for(robot, t));
    ASSERT_TRUE(env.ok());
    for (uint64_t seed : {1u, 2u, 3u}) {
      ASSERT_TRUE((*env)->reset(seed).ok());
      EXPECT_FALSE((*env)->success()) << task_family_name(t) << " succeeds at reset";
      const RobotState st = (*env)->robot_state();
      Command still;  // zero motion, gripper as it is
      still.hand[0].grip = st.grip[0];
      still.hand[1].grip = st.grip[1];
      const std::vector<float> a = encode_action((*env)->config().action, still, st);
      for (int i = 0; i < 20; ++i) ASSERT_TRUE((*env)->step(a).ok());
      EXPECT_FALSE((*env)->success()) << task_family_name(t) << " succeeds without doing anything";
    }
  }
}

TEST(SimSuccess, StepLimitEndsTheEpisode) {
  auto env = Env::create(config_for("sim_panda", TaskFamily::kLift));
  ASSERT_TRUE(env.ok());
  ASSERT_TRUE((*env)->reset(5).ok());
  EXPECT_EQ((*env)->max_steps(), 100);  // 10 s at 10 Hz
  std::vector<float> a(7, 0.0f);
  a[6] = -1;
  while (!(*env)->done()) ASSERT_TRUE((*env)->step(a).ok());
  EXPECT_EQ((*env)->steps(), 100);
}

TEST(SimDeterminism, SameSeedSameEpisodeDifferentSeedDifferentScene) {
  auto cfg = config_for("sim_panda", TaskFamily::kPickPlace);
  auto a = Env::create(cfg);
  auto b = Env::create(cfg);
  ASSERT_TRUE(a.ok() && b.ok());
  RolloutOptions ro;
  ro.keep_states = true;
  auto ra = run_expert_episode(**a, 99, ro);
  auto rb = run_expert_episode(**b, 99, ro);
  ASSERT_TRUE(ra.ok() && rb.ok());
  EXPECT_EQ(ra->actions, rb->actions);
  EXPECT_EQ(ra->states, rb->states);
  EXPECT_EQ(ra->instruction, rb->instruction);
  auto rc = run_expert_episode(**a, 100, ro);  // the same env again, another seed
  ASSERT_TRUE(rc.ok());
  EXPECT_NE(ra->states.front(), rc->states.front());
  auto rd = run_expert_episode(**a, 99, ro);  // and back: reset really resets
  ASSERT_TRUE(rd.ok());
  EXPECT_EQ(ra->states, rd->states);
}

TEST(SimInstructions, SeveralParaphrasesPerTask) {
  for (TaskFamily t : all_task_families()) {
    std::string robot = t == TaskFamily::kNavigate       ? "sim_stretch_base"
                        : t == TaskFamily::kBimanualLift ? "sim_aloha"
                                                         : "sim_panda";
    auto env = Env::create(config_for(robot, t));
    ASSERT_TRUE(env.ok());
    ASSERT_TRUE((*env)->reset(3).ok());
    const auto p = (*env)->paraphrases();
    EXPECT_GE(p.size(), 4u) << task_family_name(t);
    EXPECT_NE(std::find(p.begin(), p.end(), (*env)->instruction()), p.end());
    std::set<std::string> seen;
    for (uint64_t s = 0; s < 30; ++s) {
      ASSERT_TRUE((*env)->reset(s).ok());
      seen.insert((*env)->instruction());
    }
    EXPECT_GE(seen.size(), 3u) << task_family_name(t) << ": instructions do not vary";
  }
}

TEST(SimRandomization, ObjectsMoveBetweenEpisodes) {
  auto env = Env::create(config_for("sim_panda", TaskFamily::kLift));
  ASSERT_TRUE(env.ok());
  std::set<std::pair<int, int>> cells;
  for (uint64_t s = 0; s < 10; ++s) {
    auto o = (*env)->reset(s);
    ASSERT_TRUE(o.ok());
    const auto& obj = o->low_dim["object"];
    cells.insert({static_cast<int>(obj[0] * 100), static_cast<int>(obj[1] * 100)});
  }
  EXPECT_GE(cells.size(), 8u);
}

}  // namespace
}  // namespace rold::sim
