// Every action space round-trips through the canonical command, and executing an action
// moves the simulated end effector by what the action says.
#include <cmath>

#include <gtest/gtest.h>

#include "rold/sim/env.h"

namespace rold::sim {
namespace {

using GK = GripperConvention::Kind;

RobotState some_state() {
  RobotState s;
  s.ee_pos = {Vec3(0.05, -0.1, 0.12), Vec3(0.0, 0.2, 0.15)};
  s.ee_rot = {euler_to_quat(Vec3(0.05, -0.03, 0.4)), euler_to_quat(Vec3(0.0, 0.0, -0.2))};
  s.grip = {0.0, 1.0};
  s.dt = 0.1;
  s.base_pos = Vec3(-0.55, 0, 0);
  s.jacobian = Eigen::MatrixXd(6, 5);
  // A well-conditioned 6x5 Jacobian (rank 5).
  s.jacobian << 0.1, 0.3, -0.2, 0.05, 0.0,  //
      0.4, 0.0, 0.1, 0.0, 0.02,             //
      0.0, -0.35, -0.3, -0.1, 0.0,          //
      0.0, 0.0, 0.0, 0.0, 0.1,              //
      0.0, 1.0, 1.0, 1.0, 0.0,              //
      1.0, 0.0, 0.0, 0.0, 1.0;
  return s;
}

Command some_command(double grip) {
  Command c;
  c.hand[0].dpos = Vec3(0.012, -0.007, 0.02);
  c.hand[0].drot = Vec3(0.02, -0.01, 0.08);
  c.hand[0].grip = grip;
  c.hand[1].dpos = Vec3(-0.01, 0.004, -0.015);
  c.hand[1].drot = Vec3(0.0, 0.03, -0.05);
  c.hand[1].grip = 1.0 - grip;
  return c;
}

struct Case {
  ActionKind kind;
  GripperConvention g;
  double pos_scale, rot_scale;
  bool has_rot, has_z;
};

TEST(SimActionSpace, EveryCodecRoundTripsTheCommand) {
  const std::vector<GripperConvention> grippers = {
      {GK::kBinary, true, -1, 1},  {GK::kBinary, false, -1, 1}, {GK::kBinary, true, 0, 1},
      {GK::kBinary, false, 0, 1},  {GK::kContinuous, true, 0, 1}, {GK::kContinuous, false, 0, 0.8f},
      {GK::kRelative, true, -1, 1}, {GK::kRelative, false, -1, 1}};
  const std::vector<Case> kinds = {
      {ActionKind::kDeltaPosEuler, {}, 1, 1, true, true},     {ActionKind::kDeltaPosEuler, {}, 40, 1 / 0.15, true, true},
      {ActionKind::kDeltaPosQuat, {}, 1, 1, true, true},      {ActionKind::kAbsPosEuler, {}, 1000, 180 / M_PI, true, true},
      {ActionKind::kAbsPosEuler, {}, 1, 1, true, true},       {ActionKind::kAbsPosQuat, {}, 1, 1, true, true},
      {ActionKind::kDeltaPos, {}, 1, 1, false, true},         {ActionKind::kBimanualDeltaEuler, {}, 1, 1, true, true}};
  const RobotState st = some_state();
  for (const auto& k : kinds)
    for (const auto& g : grippers)
      for (double grip : {0.0, 1.0}) {
        ActionSpec spec;
        spec.kind = k.kind;
        spec.gripper = g;
        spec.pos_scale = k.pos_scale;
        spec.rot_scale = k.rot_scale;
        Command c = some_command(grip);
        if (!k.has_rot) c.hand[0].drot.setZero();
        if (g.kind == GK::kContinuous) c.hand[0].grip = c.hand[1].grip = 0.3;
        const std::vector<float> a = encode_action(spec, c, st);
        ASSERT_EQ(static_cast<int>(a.size()), spec.dim());
        auto d = decode_action(spec, a, st);
        ASSERT_TRUE(d.ok()) << d.status().to_string();
        const int hands = k.kind == ActionKind::kBimanualDeltaEuler ? 2 : 1;
        for (int h = 0; h < hands; ++h) {
          SCOPED_TRACE(std::string(action_kind_name(k.kind)) + " gripper " + gripper_kind_name(g.kind) +
                       (g.close_is_positive ? " close+" : " open+") + " hand " + std::to_string(h));
          const double tol = k.pos_scale >= 1000 ? 2e-5 : 2e-6;  // float32 millimetres
          EXPECT_LT((d->hand[h].dpos - c.hand[h].dpos).norm(), tol);
          EXPECT_LT((d->hand[h].drot - c.hand[h].drot).norm(), 1e-5);
          EXPECT_NEAR(d->hand[h].grip, c.hand[h].grip, 1e-6);
        }
      }
}

TEST(SimActionSpace, GripperConventionsHaveTheDeclaredSigns) {
  const RobotState st = some_state();  // hand 0 open
  auto grip_value = [&](GripperConvention g, double target) {
    ActionSpec spec;
    spec.kind = ActionKind::kDeltaPos;
    spec.gripper = g;
    Command c;
    c.hand[0].grip = target;
    return encode_action(spec, c, st).back();
  };
  EXPECT_EQ(grip_value({GK::kBinary, true, -1, 1}, 1), 1.0f);
  EXPECT_EQ(grip_value({GK::kBinary, true, -1, 1}, 0), -1.0f);
  EXPECT_EQ(grip_value({GK::kBinary, false, 0, 1}, 1), 0.0f);  // bridge open_gripper: closed = 0
  EXPECT_EQ(grip_value({GK::kBinary, false, 0, 1}, 0), 1.0f);
  EXPECT_EQ(grip_value({GK::kContinuous, false, 0, 1}, 0.25), 0.75f);
  EXPECT_EQ(grip_value({GK::kRelative, true, -1, 1}, 1), 1.0f);   // open -> close: +1
  EXPECT_EQ(grip_value({GK::kRelative, true, -1, 1}, 0), 0.0f);   // already open: no change
  EXPECT_EQ(grip_value({GK::kRelative, false, -1, 1}, 1), -1.0f);
}

TEST(SimActionSpace, JointVelocityActionsRoundTrip) {
  ActionSpec spec;
  spec.kind = ActionKind::kJointVelocity;
  spec.gripper = {GK::kRelative, true, -1, 1};
  const RobotState st = some_state();
  const std::vector<float> a = {0.3f, -0.2f, 0.15f, 0.05f, -0.4f, 1.0f};
  auto c = decode_action(spec, a, st);
  ASSERT_TRUE(c.ok());
  const std::vector<float> b = encode_action(spec, *c, st);
  ASSERT_EQ(b.size(), a.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i], b[i], 2e-3) << i;
}

TEST(SimActionSpace, RejectsWrongLengthAndNonFinite) {
  ActionSpec spec;
  const RobotState st = some_state();
  EXPECT_FALSE(decode_action(spec, std::vector<float>{0, 0, 0}, st).ok());
  std::vector<float> a(7, 0.0f);
  a[2] = std::nanf("");
  EXPECT_FALSE(decode_action(spec, a, st).ok());
  spec.kind = ActionKind::kDeltaPosQuat;
  EXPECT_FALSE(decode_action(spec, std::vector<float>(8, 0.0f), st).ok());  // zero quaternion
}

TEST(SimEuler, ConversionsAreInverse) {
  for (double r : {-0.5, 0.0, 0.3})
    for (double p : {-1.2, 0.0, 0.7})
      for (double y : {-3.0, -0.4, 0.0, 2.5}) {
        const Vec3 e(r, p, y);
        EXPECT_LT((quat_to_euler(euler_to_quat(e)) - e).norm(), 1e-9);
      }
  EXPECT_NEAR(wrap_angle(3 * M_PI), M_PI, 1e-12);
  EXPECT_NEAR(wrap_angle(-0.5), -0.5, 1e-12);
}

// Executing an action in the simulator moves the end effector by the decoded command.
TEST(SimEmbodiment, EveryEmbodimentExecutesItsActionSpace) {
  for (const auto& e : embodiments()) {
    SCOPED_TRACE(e.name);
    EnvConfig cfg;
    cfg.embodiment = e.name;
    cfg.action = default_action_spec(e);
    cfg.task = e.control == ControlKind::kWheeledBase ? TaskFamily::kNavigate
               : e.control == ControlKind::kBimanual ? TaskFamily::kBimanualLift
                                                     : TaskFamily::kReach;
    auto env = Env::create(cfg);
    ASSERT_TRUE(env.ok()) << env.status().to_string();
    auto o0 = (*env)->reset(7);
    ASSERT_TRUE(o0.ok());
    Command c;
    c.hand[0].dpos = e.control == ControlKind::kWheeledBase ? Vec3(0.03, 0, 0) : Vec3(0.012, -0.01, 0.008);
    if (e.control == ControlKind::kPlanarPusher) c.hand[0].dpos.z() = 0;
    c.hand[1].dpos = Vec3(-0.01, 0.01, 0.01);
    const std::vector<float> a = encode_action(cfg.action, c, (*env)->robot_state());
    auto cmd = (*env)->decode(a);
    ASSERT_TRUE(cmd.ok());
    const Vec3 before(o0->low_dim["ee_pos"][0], o0->low_dim["ee_pos"][1], o0->low_dim["ee_pos"][2]);
    Observation o;
    for (int i = 0; i < 3; ++i) {  // the same command again is the same displacement each period
      auto r = (*env)->step(a);
      ASSERT_TRUE(r.ok());
      o = *r;
    }
    {  // one still period: the welded hand catches up with its target
      Command still;
      const std::vector<float> hold = encode_action(cfg.action, still, (*env)->robot_state());
      auto r = (*env)->step(hold);
      ASSERT_TRUE(r.ok());
      o = *r;
    }
    const Vec3 after(o.low_dim["ee_pos"][0], o.low_dim["ee_pos"][1], o.low_dim["ee_pos"][2]);
    Vec3 expect = 3 * cmd->hand[0].dpos;
    if (e.control == ControlKind::kWheeledBase) {
      const double yaw = o0->low_dim["base_pose"][2];
      expect = 3 * cmd->hand[0].dpos.x() * Vec3(std::cos(yaw), std::sin(yaw), 0);
    }
    // Joint-space control tracks through position servos and a Jacobian: a looser bound.
    const double tol = e.control == ControlKind::kJointArm ? 0.006 : 0.002;
    EXPECT_LT((after - before - expect).norm(), tol) << "moved " << (after - before).transpose() << " expected "
                                                   << expect.transpose();
  }
}

TEST(SimEmbodiment, RejectsAnActionSpaceThatDoesNotFit) {
  EnvConfig cfg;
  cfg.embodiment = "sim_pusher";
  cfg.task = TaskFamily::kPush;
  cfg.action.kind = ActionKind::kDeltaPosEuler;
  auto env = Env::create(cfg);
  ASSERT_FALSE(env.ok());
  EXPECT_NE(env.status().message().find("does not fit"), std::string::npos);
  cfg.embodiment = "no_such_robot";
  EXPECT_EQ(Env::create(cfg).status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace rold::sim
