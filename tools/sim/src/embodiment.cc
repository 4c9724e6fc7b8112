#include "rold/sim/embodiment.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

namespace rold::sim {

const char* control_kind_name(ControlKind kind) {
  switch (kind) {
    case ControlKind::kMocapHand: return "mocap_hand";
    case ControlKind::kJointArm: return "joint_arm";
    case ControlKind::kPlanarPusher: return "planar_pusher";
    case ControlKind::kWheeledBase: return "wheeled_base";
    case ControlKind::kBimanual: return "bimanual";
  }
  return "?";
}

const char* action_kind_name(ActionKind kind) {
  switch (kind) {
    case ActionKind::kDeltaPosEuler: return "delta_pos_euler";
    case ActionKind::kDeltaPosQuat: return "delta_pos_quat";
    case ActionKind::kAbsPosEuler: return "abs_pos_euler";
    case ActionKind::kAbsPosQuat: return "abs_pos_quat";
    case ActionKind::kDeltaPos: return "delta_pos";
    case ActionKind::kJointVelocity: return "joint_velocity";
    case ActionKind::kPlanar2D: return "planar_2d";
    case ActionKind::kBaseVelocity: return "base_velocity";
    case ActionKind::kBimanualDeltaEuler: return "bimanual_delta_euler";
  }
  return "?";
}

const char* gripper_kind_name(GripperConvention::Kind kind) {
  switch (kind) {
    case GripperConvention::Kind::kNone: return "none";
    case GripperConvention::Kind::kBinary: return "binary";
    case GripperConvention::Kind::kContinuous: return "continuous";
    case GripperConvention::Kind::kRelative: return "relative";
  }
  return "?";
}

const std::vector<EmbodimentSpec>& embodiments() {
  static const std::vector<EmbodimentSpec> kAll = [] {
    std::vector<EmbodimentSpec> v;
    using M = CameraMount;
    {
      EmbodimentSpec e;
      e.name = "sim_panda"; e.robot = "Franka Panda (parallel jaw, 8 cm)";
      e.finger_open_half = 0.04; e.finger_length = 0.05; e.finger_width = 0.011;
      e.max_speed = 0.25; e.default_hz = 10;
      e.rgba = {0.92f, 0.92f, 0.92f, 1};
      e.cameras = {M::kFront, M::kWrist, M::kSide};
      v.push_back(e);
    }
    {
      EmbodimentSpec e;
      e.name = "sim_widowx"; e.robot = "WidowX 250 (small gripper, small workspace)";
      e.finger_open_half = 0.03; e.finger_length = 0.035; e.finger_width = 0.008;
      e.max_speed = 0.16; e.max_yaw_rate = 1.0; e.default_hz = 5;
      e.workspace_lo = {-0.18, -0.22, 0.015}; e.workspace_hi = {0.18, 0.22, 0.25};
      e.base_pos = {-0.42, 0, 0};
      e.rgba = {0.15f, 0.15f, 0.17f, 1};
      e.cameras = {M::kOverShoulder, M::kWrist};
      v.push_back(e);
    }
    {
      EmbodimentSpec e;
      e.name = "sim_ur5"; e.robot = "UR5 with a Robotiq 2F-85 (wide, short fingers)";
      e.finger_open_half = 0.0425; e.finger_length = 0.045; e.finger_width = 0.016;
      e.max_speed = 0.3; e.default_hz = 10;
      e.workspace_lo = {-0.28, -0.32, 0.015}; e.workspace_hi = {0.28, 0.32, 0.4};
      e.base_pos = {-0.6, 0, 0};
      e.rgba = {0.35f, 0.55f, 0.75f, 1};
      e.cameras = {M::kFront, M::kWrist, M::kTop};
      v.push_back(e);
    }
    {
      EmbodimentSpec e;
      e.name = "sim_xarm"; e.robot = "UFactory xArm 7 (absolute pose control)";
      e.finger_open_half = 0.043; e.finger_length = 0.055; e.finger_width = 0.013;
      e.max_speed = 0.25; e.default_hz = 10;
      e.base_pos = {-0.5, 0, 0};
      e.rgba = {0.85f, 0.85f, 0.8f, 1};
      e.cameras = {M::kFront, M::kTop, M::kWrist};
      v.push_back(e);
    }
    {
      EmbodimentSpec e;
      e.name = "sim_jaco"; e.robot = "Kinova Jaco-like 5-DOF arm driven by joint velocities";
      e.control = ControlKind::kJointArm;
      e.finger_open_half = 0.035; e.finger_length = 0.045; e.finger_width = 0.01;
      e.max_speed = 0.2; e.max_yaw_rate = 1.0; e.default_hz = 10;
      e.workspace_lo = {-0.2, -0.22, 0.015}; e.workspace_hi = {0.2, 0.22, 0.3};
      e.base_pos = {-0.5, 0, 0};
      e.rgba = {0.25f, 0.25f, 0.3f, 1};
      e.cameras = {M::kFront, M::kWrist};
      v.push_back(e);
    }
    {
      EmbodimentSpec e;
      e.name = "sim_sawyer"; e.robot = "Rethink Sawyer (long narrow fingers, fast control)";
      e.finger_open_half = 0.035; e.finger_length = 0.06; e.finger_width = 0.009;
      e.max_speed = 0.3; e.default_hz = 20;
      e.rgba = {0.75f, 0.15f, 0.15f, 1};
      e.cameras = {M::kSide, M::kWrist, M::kFront};
      v.push_back(e);
    }
    {
      EmbodimentSpec e;
      e.name = "sim_pusher"; e.robot = "Planar pusher (Language-Table-like, 2-D actions)";
      e.control = ControlKind::kPlanarPusher;
      e.finger_open_half = 0; e.max_speed = 0.2; e.default_hz = 10;
      e.workspace_lo = {-0.25, -0.3, 0.03}; e.workspace_hi = {0.25, 0.3, 0.03};
      e.rgba = {0.2f, 0.6f, 0.3f, 1};
      e.cameras = {M::kTop, M::kFront};
      v.push_back(e);
    }
    {
      EmbodimentSpec e;
      e.name = "sim_stretch_base"; e.robot = "Wheeled mobile base (navigation)";
      e.control = ControlKind::kWheeledBase;
      e.finger_open_half = 0; e.max_speed = 0.5; e.max_yaw_rate = 1.5; e.default_hz = 10;
      e.workspace_lo = {-1.5, -1.5, 0}; e.workspace_hi = {1.5, 1.5, 0};
      e.base_pos = {0, 0, 0};
      e.rgba = {0.9f, 0.5f, 0.1f, 1};
      e.cameras = {M::kBaseFront, M::kTop};
      v.push_back(e);
    }
    {
      EmbodimentSpec e;
      e.name = "sim_aloha"; e.robot = "Bi-manual pair of small grippers";
      e.control = ControlKind::kBimanual;
      e.finger_open_half = 0.03; e.finger_length = 0.04; e.finger_width = 0.009;
      e.max_speed = 0.2; e.default_hz = 10;
      e.rgba = {0.3f, 0.3f, 0.35f, 1};
      e.cameras = {M::kTop, M::kWrist, M::kWrist2};
      v.push_back(e);
    }
    return v;
  }();
  return kAll;
}

Result<const EmbodimentSpec*> find_embodiment(const std::string& name) {
  for (const auto& e : embodiments())
    if (e.name == name) return &e;
  return not_found("no embodiment named '" + name + "'");
}

// ---- rotations ------------------------------------------------------------------

double wrap_angle(double a) {
  a = std::fmod(a + M_PI, 2 * M_PI);
  if (a <= 0) a += 2 * M_PI;
  return a - M_PI;
}

Quat euler_to_quat(const Vec3& rpy) {
  return Quat(Eigen::AngleAxisd(rpy.z(), Vec3::UnitZ()) * Eigen::AngleAxisd(rpy.y(), Vec3::UnitY()) *
              Eigen::AngleAxisd(rpy.x(), Vec3::UnitX()));
}

Vec3 quat_to_euler(const Quat& q) {
  const Eigen::Matrix3d r = q.normalized().toRotationMatrix();
  const double sp = std::clamp(-r(2, 0), -1.0, 1.0);
  return {std::atan2(r(2, 1), r(2, 2)), std::asin(sp), std::atan2(r(1, 0), r(0, 0))};
}

// ---- gripper ------------------------------------------------------------------------

namespace {

using GK = GripperConvention::Kind;

float encode_gripper(const GripperConvention& g, double target, double state) {
  const bool closed = target >= 0.5;
  switch (g.kind) {
    case GK::kNone: return 0.0f;
    case GK::kBinary: return (closed == g.close_is_positive) ? g.high : g.low;
    case GK::kContinuous: {
      const double c = std::clamp(target, 0.0, 1.0);
      const double t = g.close_is_positive ? c : 1.0 - c;
      return static_cast<float>(g.low + t * (g.high - g.low));
    }
    case GK::kRelative: {
      if (closed == (state >= 0.5)) return 0.0f;
      return (closed == g.close_is_positive) ? 1.0f : -1.0f;
    }
  }
  return 0.0f;
}

double decode_gripper(const GripperConvention& g, float v, double state) {
  switch (g.kind) {
    case GK::kNone: return state;
    case GK::kBinary: {
      const bool high_side = v > 0.5f * (g.low + g.high);
      return (high_side == g.close_is_positive) ? 1.0 : 0.0;
    }
    case GK::kContinuous: {
      const double t = std::clamp((v - g.low) / static_cast<double>(g.high - g.low), 0.0, 1.0);
      return g.close_is_positive ? t : 1.0 - t;
    }
    case GK::kRelative:
      if (std::fabs(v) < 0.5f) return state;
      return ((v > 0) == g.close_is_positive) ? 1.0 : 0.0;
  }
  return state;
}

bool has_gripper(const ActionSpec& s) { return s.gripper.kind != GK::kNone; }

Vec3 rotvec(const Quat& q) {
  Eigen::AngleAxisd aa(q.normalized());
  double angle = aa.angle();
  if (angle > M_PI) angle -= 2 * M_PI;
  return aa.axis() * angle;
}

Quat from_rotvec(const Vec3& v) {
  const double angle = v.norm();
  if (angle < 1e-12) return Quat::Identity();
  return Quat(Eigen::AngleAxisd(angle, v / angle));
}

void put_quat(const Quat& q0, std::vector<float>* out) {
  Quat q = q0.normalized();
  if (q.w() < 0) q.coeffs() *= -1;  // canonical hemisphere: same rotation, deterministic sign
  out->push_back(static_cast<float>(q.x()));
  out->push_back(static_cast<float>(q.y()));
  out->push_back(static_cast<float>(q.z()));
  out->push_back(static_cast<float>(q.w()));
}

Result<Quat> get_quat(std::span<const float> a, size_t at) {
  Quat q(a[at + 3], a[at], a[at + 1], a[at + 2]);  // stored x y z w
  if (q.norm() < 1e-6) return data_error("quaternion with zero norm in action");
  return q.normalized();
}

}  // namespace

int ActionSpec::dim() const {
  const int g = has_gripper(*this) ? 1 : 0;
  switch (kind) {
    case ActionKind::kDeltaPosEuler: return 6 + g;
    case ActionKind::kDeltaPosQuat: return 7 + g;
    case ActionKind::kAbsPosEuler: return 6 + g;
    case ActionKind::kAbsPosQuat: return 7 + g;
    case ActionKind::kDeltaPos: return 3 + g;
    case ActionKind::kJointVelocity: return 5 + g;
    case ActionKind::kPlanar2D: return 2;
    case ActionKind::kBaseVelocity: return 2;
    case ActionKind::kBimanualDeltaEuler: return 14;
  }
  return 0;
}

std::vector<float> encode_action(const ActionSpec& spec, const Command& cmd, const RobotState& st) {
  std::vector<float> a;
  a.reserve(16);
  const HandCommand& h = cmd.hand[0];
  auto put3 = [&](const Vec3& v, double scale) {
    for (int i = 0; i < 3; ++i) a.push_back(static_cast<float>(v[i] * scale));
  };
  auto put_grip = [&](const HandCommand& hc, double state) {
    if (has_gripper(spec)) a.push_back(encode_gripper(spec.gripper, hc.grip, state));
  };
  switch (spec.kind) {
    case ActionKind::kDeltaPosEuler:
      put3(h.dpos, spec.pos_scale);
      put3(h.drot, spec.rot_scale);
      put_grip(h, st.grip[0]);
      break;
    case ActionKind::kDeltaPosQuat:
      put3(h.dpos, spec.pos_scale);
      put_quat(euler_to_quat(h.drot), &a);
      put_grip(h, st.grip[0]);
      break;
    case ActionKind::kAbsPosEuler:
    case ActionKind::kAbsPosQuat: {
      put3(st.ee_pos[0] + h.dpos - st.base_pos, spec.pos_scale);
      const Quat target = euler_to_quat(h.drot) * st.ee_rot[0];
      if (spec.kind == ActionKind::kAbsPosEuler) put3(quat_to_euler(target), spec.rot_scale);
      else put_quat(target, &a);
      put_grip(h, st.grip[0]);
      break;
    }
    case ActionKind::kDeltaPos:
      put3(h.dpos, spec.pos_scale);
      put_grip(h, st.grip[0]);
      break;
    case ActionKind::kJointVelocity: {
      const Eigen::MatrixXd& j = st.jacobian;
      assert(j.rows() == 6 && j.cols() == 5);
      Eigen::Matrix<double, 6, 1> x;
      x.head<3>() = h.dpos / st.dt;
      x.tail<3>() = rotvec(euler_to_quat(h.drot)) / st.dt;
      const double lambda = 1e-3;
      const Eigen::MatrixXd jjt = j * j.transpose() + lambda * lambda * Eigen::MatrixXd::Identity(6, 6);
      const Eigen::VectorXd qd = j.transpose() * jjt.ldlt().solve(x);
      for (int i = 0; i < 5; ++i) a.push_back(static_cast<float>(qd[i] * spec.rot_scale));
      put_grip(h, st.grip[0]);
      break;
    }
    case ActionKind::kPlanar2D:
      a.push_back(static_cast<float>(h.dpos.x() * spec.pos_scale));
      a.push_back(static_cast<float>(h.dpos.y() * spec.pos_scale));
      break;
    case ActionKind::kBaseVelocity:
      a.push_back(static_cast<float>(h.dpos.x() / st.dt * spec.pos_scale));
      a.push_back(static_cast<float>(h.drot.z() / st.dt * spec.rot_scale));
      break;
    case ActionKind::kBimanualDeltaEuler:
      for (int k = 0; k < 2; ++k) {
        put3(cmd.hand[k].dpos, spec.pos_scale);
        put3(cmd.hand[k].drot, spec.rot_scale);
        a.push_back(encode_gripper(spec.gripper, cmd.hand[k].grip, st.grip[k]));
      }
      break;
  }
  assert(static_cast<int>(a.size()) == spec.dim());
  if (spec.clip > 0)
    for (float& v : a) v = std::clamp(v, static_cast<float>(-spec.clip), static_cast<float>(spec.clip));
  return a;
}

Result<Command> decode_action(const ActionSpec& spec, std::span<const float> a, const RobotState& st) {
  if (static_cast<int>(a.size()) != spec.dim())
    return data_error("action has " + std::to_string(a.size()) + " values, " +
                      action_kind_name(spec.kind) + " needs " + std::to_string(spec.dim()));
  for (float v : a)
    if (!std::isfinite(v)) return data_error("non-finite value in action");
  std::vector<float> clipped;
  if (spec.clip > 0) {  // out-of-range commands saturate, as robosuite's controllers do
    clipped.assign(a.begin(), a.end());
    for (float& v : clipped) v = std::clamp(v, static_cast<float>(-spec.clip), static_cast<float>(spec.clip));
    a = clipped;
  }
  Command c;
  HandCommand& h = c.hand[0];
  h.grip = st.grip[0];
  c.hand[1].grip = st.grip[1];
  auto get3 = [&](size_t at, double scale) {
    return Vec3(a[at] / scale, a[at + 1] / scale, a[at + 2] / scale);
  };
  const size_t n = a.size();
  switch (spec.kind) {
    case ActionKind::kDeltaPosEuler:
      h.dpos = get3(0, spec.pos_scale);
      h.drot = get3(3, spec.rot_scale);
      if (has_gripper(spec)) h.grip = decode_gripper(spec.gripper, a[6], st.grip[0]);
      break;
    case ActionKind::kDeltaPosQuat: {
      h.dpos = get3(0, spec.pos_scale);
      ROLD_ASSIGN_OR_RETURN(Quat q, get_quat(a, 3));
      h.drot = quat_to_euler(q);
      if (has_gripper(spec)) h.grip = decode_gripper(spec.gripper, a[7], st.grip[0]);
      break;
    }
    case ActionKind::kAbsPosEuler:
    case ActionKind::kAbsPosQuat: {
      h.dpos = get3(0, spec.pos_scale) + st.base_pos - st.ee_pos[0];
      Quat target;
      if (spec.kind == ActionKind::kAbsPosEuler) {
        target = euler_to_quat(get3(3, spec.rot_scale));
      } else {
        ROLD_ASSIGN_OR_RETURN(Quat q, get_quat(a, 3));
        target = q;
      }
      h.drot = quat_to_euler(target * st.ee_rot[0].inverse());
      if (has_gripper(spec)) h.grip = decode_gripper(spec.gripper, a[n - 1], st.grip[0]);
      break;
    }
    case ActionKind::kDeltaPos:
      h.dpos = get3(0, spec.pos_scale);
      if (has_gripper(spec)) h.grip = decode_gripper(spec.gripper, a[3], st.grip[0]);
      break;
    case ActionKind::kJointVelocity: {
      const Eigen::MatrixXd& j = st.jacobian;
      assert(j.rows() == 6 && j.cols() == 5);
      Eigen::VectorXd qd(5);
      for (int i = 0; i < 5; ++i) qd[i] = a[i] / spec.rot_scale;
      const Eigen::VectorXd v = j * qd * st.dt;
      h.dpos = v.head<3>();
      h.drot = quat_to_euler(from_rotvec(v.tail<3>()));
      if (has_gripper(spec)) h.grip = decode_gripper(spec.gripper, a[5], st.grip[0]);
      break;
    }
    case ActionKind::kPlanar2D:
      h.dpos = Vec3(a[0] / spec.pos_scale, a[1] / spec.pos_scale, 0);
      break;
    case ActionKind::kBaseVelocity:
      h.dpos = Vec3(a[0] / spec.pos_scale * st.dt, 0, 0);
      h.drot = Vec3(0, 0, a[1] / spec.rot_scale * st.dt);
      break;
    case ActionKind::kBimanualDeltaEuler:
      for (int k = 0; k < 2; ++k) {
        c.hand[k].dpos = get3(7 * k, spec.pos_scale);
        c.hand[k].drot = get3(7 * k + 3, spec.rot_scale);
        c.hand[k].grip = decode_gripper(spec.gripper, a[7 * k + 6], st.grip[k]);
      }
      break;
  }
  return c;
}

}  // namespace rold::sim
