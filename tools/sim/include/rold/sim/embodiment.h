// Simulated robots ("embodiments") and their action spaces.
//
// An embodiment is a physical robot in the scene (gripper geometry and width, workspace,
// speed, cameras, how it is driven). An ActionSpec is how one data set writes that robot's
// action vector (layout, units, gripper convention). Every action space converts to and
// from one canonical command (per hand: a world-frame position delta in metres, an
// extrinsic roll/pitch/yaw delta in radians, a gripper closedness target in [0, 1]).
#pragma once

#include <array>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "rold/shards/status.h"

namespace rold::sim {

using Vec3 = Eigen::Vector3d;
using Quat = Eigen::Quaterniond;

// ---- how the robot is driven ------------------------------------------------------

enum class ControlKind {
  kMocapHand,     // a floating parallel gripper that follows a Cartesian target
  kJointArm,      // a 5-DOF articulated arm (yaw, 3 pitch joints, wrist roll) with a gripper
  kPlanarPusher,  // a cylinder that slides on the table (x, y only)
  kWheeledBase,   // a mobile base on the floor (forward speed, turn rate): navigation
  kBimanual,      // two floating grippers
};
const char* control_kind_name(ControlKind kind);

enum class CameraMount { kFront, kSide, kTop, kOverShoulder, kWrist, kWrist2, kBaseFront };

struct EmbodimentSpec {
  std::string name;
  std::string robot;           // the real robot it imitates (documentation only)
  ControlKind control = ControlKind::kMocapHand;
  double finger_open_half = 0.04;   // m: each finger's travel from the centre
  double finger_length = 0.05;      // m
  double finger_width = 0.012;      // m, half extent along the hand's x axis
  double max_speed = 0.25;          // m/s of the end effector (expert's limit)
  double max_yaw_rate = 1.5;        // rad/s
  double default_hz = 10.0;
  Vec3 workspace_lo{-0.25, -0.3, 0.015};
  Vec3 workspace_hi{0.25, 0.3, 0.35};
  Vec3 base_pos{-0.55, 0.0, 0.0};   // robot base (frame of absolute actions)
  std::array<float, 4> rgba{0.8f, 0.8f, 0.8f, 1.0f};
  std::vector<CameraMount> cameras;  // mounts this robot's data sets may use
};

// All embodiments; names are unique.
const std::vector<EmbodimentSpec>& embodiments();
Result<const EmbodimentSpec*> find_embodiment(const std::string& name);

// ---- the canonical command ----------------------------------------------------------

struct HandCommand {
  Vec3 dpos = Vec3::Zero();   // m, world frame
  Vec3 drot = Vec3::Zero();   // rad, extrinsic x-y-z Euler delta: R_new = Rz Ry Rx * R_old
  double grip = 0.0;          // closedness target: 0 open, 1 closed
};
struct Command {
  std::array<HandCommand, 2> hand;  // hand[1] only for kBimanual; base: dpos.x = forward, drot.z = turn
};

// What a codec may need from the robot's current state.
struct RobotState {
  std::array<Vec3, 2> ee_pos{Vec3::Zero(), Vec3::Zero()};         // world
  std::array<Quat, 2> ee_rot{Quat::Identity(), Quat::Identity()};  // relative to "fingers down"
  std::array<double, 2> grip{0.0, 0.0};  // closedness last commanded
  Eigen::MatrixXd jacobian;   // 6 x n arm Jacobian of the end effector (kJointArm)
  double dt = 0.1;            // control period, s
  Vec3 base_pos = Vec3::Zero();  // robot base, the frame of absolute actions
  double base_yaw = 0.0;      // kWheeledBase
};

// ---- action spaces ------------------------------------------------------------------

enum class ActionKind {
  kDeltaPosEuler,   // [dx dy dz droll dpitch dyaw g]
  kDeltaPosQuat,    // [dx dy dz qx qy qz qw g]: delta rotation as a quaternion
  kAbsPosEuler,     // [x y z roll pitch yaw g]: absolute target in the robot base frame
  kAbsPosQuat,      // [x y z qx qy qz qw g]
  kDeltaPos,        // [dx dy dz g]
  kJointVelocity,   // [qd0 .. qd4 g]: joint velocities (rad/s) of the 5-DOF arm
  kPlanar2D,        // [dx dy]
  kBaseVelocity,    // [v omega]: forward speed (m/s), turn rate (rad/s)
  kBimanualDeltaEuler,  // 2 x [dx dy dz droll dpitch dyaw g]
};
const char* action_kind_name(ActionKind kind);

struct GripperConvention {
  enum class Kind { kNone, kBinary, kContinuous, kRelative };
  Kind kind = Kind::kBinary;
  bool close_is_positive = true;  // the high value closes
  float low = -1.0f, high = 1.0f; // binary: the two values; continuous: the range;
                                  // relative: -1 / 0 / +1 with `high` meaning "change towards high"
};
const char* gripper_kind_name(GripperConvention::Kind kind);

struct ActionSpec {
  ActionKind kind = ActionKind::kDeltaPosEuler;
  double pos_scale = 1.0;   // action units per metre (1000: millimetres; 1/step: normalized)
  double rot_scale = 1.0;   // action units per radian (57.3: degrees)
  GripperConvention gripper;
  double clip = 0;          // > 0: every value is clipped to [-clip, clip] (normalized spaces)
  int dim() const;
};

// Canonical command -> action vector (float32, as stored). Absolute kinds add the delta to
// the current pose; kJointVelocity solves J qd = [dpos; drot] / dt by damped least squares.
std::vector<float> encode_action(const ActionSpec& spec, const Command& command,
                                 const RobotState& state);
// Action vector -> canonical command. Fails on a wrong length or a non-finite value.
Result<Command> decode_action(const ActionSpec& spec, std::span<const float> action,
                              const RobotState& state);

// Helpers shared by codecs, scene and tasks.
Quat euler_to_quat(const Vec3& rpy);   // extrinsic x-y-z: Rz(y) Ry(p) Rx(r)
Vec3 quat_to_euler(const Quat& q);     // inverse of euler_to_quat, angles in (-pi, pi]
double wrap_angle(double a);           // to (-pi, pi]

}  // namespace rold::sim
