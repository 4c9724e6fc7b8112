#include "rold/sim/env.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <mutex>

#include <Eigen/Dense>

#include "rold/sim/scene.h"

namespace rold::sim {

namespace {

const Quat kDown(0, 1, 0, 0);  // w x y z: fingers pointing down

bool action_fits(ActionKind a, ControlKind c) {
  switch (c) {
    case ControlKind::kMocapHand:
      return a == ActionKind::kDeltaPosEuler || a == ActionKind::kDeltaPosQuat || a == ActionKind::kAbsPosEuler ||
             a == ActionKind::kAbsPosQuat || a == ActionKind::kDeltaPos;
    case ControlKind::kJointArm: return a == ActionKind::kJointVelocity;
    case ControlKind::kPlanarPusher: return a == ActionKind::kPlanar2D;
    case ControlKind::kWheeledBase: return a == ActionKind::kBaseVelocity;
    case ControlKind::kBimanual: return a == ActionKind::kBimanualDeltaEuler;
  }
  return false;
}

Vec3 clip_norm(const Vec3& v, double max) {
  const double n = v.norm();
  return n > max ? v * (max / n) : v;
}

Quat mat_to_quat(const mjtNum* xmat) {
  Eigen::Matrix3d r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = xmat[3 * i + j];
  return Quat(r);
}

Vec3 rotvec_of(const Quat& q0) {
  Quat q = q0.normalized();
  if (q.w() < 0) q.coeffs() *= -1;
  Eigen::AngleAxisd aa(q);
  return aa.axis() * aa.angle();
}

// Keeps roll and pitch of a relative orientation within +-limit (the fingers stay roughly down).
Quat limit_tilt(const Quat& q, double limit) {
  Vec3 e = quat_to_euler(q);
  e.x() = std::clamp(e.x(), -limit, limit);
  e.y() = std::clamp(e.y(), -limit, limit);
  return euler_to_quat(e);
}

}  // namespace

ActionSpec default_action_spec(const EmbodimentSpec& robot) {
  ActionSpec a;
  a.gripper = {GripperConvention::Kind::kBinary, true, -1.0f, 1.0f};
  switch (robot.control) {
    case ControlKind::kMocapHand: a.kind = ActionKind::kDeltaPosEuler; break;
    case ControlKind::kJointArm: a.kind = ActionKind::kJointVelocity; break;
    case ControlKind::kPlanarPusher: a.kind = ActionKind::kPlanar2D; a.gripper.kind = GripperConvention::Kind::kNone; break;
    case ControlKind::kWheeledBase: a.kind = ActionKind::kBaseVelocity; a.gripper.kind = GripperConvention::Kind::kNone; break;
    case ControlKind::kBimanual: a.kind = ActionKind::kBimanualDeltaEuler; break;
  }
  return a;
}

Env::~Env() {
  renderer_.reset();  // before the model it renders
  if (d_) mj_deleteData(d_);
  if (m_) mj_deleteModel(m_);
}

Result<std::unique_ptr<Env>> Env::create(const EnvConfig& config) {
  std::unique_ptr<Env> env(new Env());
  env->config_ = config;
  ROLD_RETURN_IF_ERROR(env->build());
  return env;
}

Status Env::build() {
  ROLD_ASSIGN_OR_RETURN(robot_, find_embodiment(config_.embodiment));
  if (!action_fits(config_.action.kind, robot_->control))
    return invalid_argument(std::string("action space ") + action_kind_name(config_.action.kind) +
                            " does not fit " + robot_->name + " (" + control_kind_name(robot_->control) + ")");
  hz_ = config_.control_hz > 0 ? config_.control_hz : robot_->default_hz;
  if (hz_ < 1 || hz_ > 100) return invalid_argument("control rate must be within 1..100 Hz");
  n_sub_ = std::max(1, static_cast<int>(std::lround(1.0 / (hz_ * kSimTimestep))));
  n_hands_ = robot_->control == ControlKind::kBimanual ? 2 : 1;
  TaskContext tc;
  tc.robot = robot_;
  tc.yaw_control = config_.action.kind != ActionKind::kDeltaPos;
  ROLD_ASSIGN_OR_RETURN(task_, make_task(config_.task, tc));

  int max_w = 64, max_h = 64;
  for (const auto& c : config_.cameras) {
    if (c.width <= 0 || c.height <= 0 || c.width > 1024 || c.height > 1024)
      return invalid_argument("camera size out of range");
    max_w = std::max(max_w, c.width);
    max_h = std::max(max_h, c.height);
  }
  const std::string xml = build_scene_xml(*robot_, task_->objects_xml(), max_w, max_h);
  {
    auto vfs = std::make_unique<mjVFS>();
    mj_defaultVFS(vfs.get());
    if (mj_makeEmptyFileVFS(vfs.get(), "scene.xml", static_cast<int>(xml.size())) != 0)
      return internal_error("cannot allocate the MJCF in a virtual file");
    const int i = mj_findFileVFS(vfs.get(), "scene.xml");
    std::memcpy(vfs->filedata[i], xml.data(), xml.size());
    char err[1000] = {0};
    {
      std::lock_guard<std::recursive_mutex> lock(setup_mutex());
      m_ = mj_loadXML("scene.xml", vfs.get(), err, sizeof err);
    }
    mj_deleteVFS(vfs.get());
    if (!m_) return internal_error(std::string("MJCF did not compile: ") + err);
  }
  d_ = mj_makeData(m_);
  ROLD_RETURN_IF_ERROR(task_->bind(m_));

  for (int k = 0; k < n_hands_; ++k) {
    const int body = mj_name2id(m_, mjOBJ_BODY, kHandBody[k]);
    ee_site_[k] = mj_name2id(m_, mjOBJ_SITE, kEeSite[k]);
    if (body < 0 || ee_site_[k] < 0) return internal_error("scene lacks the hand or its ee site");
    const int target = mj_name2id(m_, mjOBJ_BODY, (std::string("mocap") + std::to_string(k)).c_str());
    mocap_[k] = m_->body_mocapid[target >= 0 ? target : body];
    const int free = mj_name2id(m_, mjOBJ_JOINT, kHandBody[k]);
    hand_free_qadr_[k] = free >= 0 ? m_->jnt_qposadr[free] : -1;
    site_offset_[k] = Vec3(m_->site_pos[3 * ee_site_[k]], m_->site_pos[3 * ee_site_[k] + 1],
                           m_->site_pos[3 * ee_site_[k] + 2]);
    const std::string K = std::to_string(k);
    for (int s = 0; s < 2; ++s) {
      const std::string n = std::string(s == 0 ? "fl" : "fr") + K;
      finger_act_[k][s] = mj_name2id(m_, mjOBJ_ACTUATOR, n.c_str());
      const int j = mj_name2id(m_, mjOBJ_JOINT, n.c_str());
      finger_qadr_[k][s] = j >= 0 ? m_->jnt_qposadr[j] : -1;
    }
  }
  if (robot_->control == ControlKind::kJointArm) {
    for (int i = 0; i < 5; ++i) {
      const int j = mj_name2id(m_, mjOBJ_JOINT, kArmJoints[i]);
      arm_act_[i] = mj_name2id(m_, mjOBJ_ACTUATOR, kArmJoints[i]);
      if (j < 0 || arm_act_[i] < 0) return internal_error("scene lacks an arm joint");
      arm_qadr_[i] = m_->jnt_qposadr[j];
      arm_dof_[i] = m_->jnt_dofadr[j];
      arm_lo_[i] = m_->jnt_range[2 * j];
      arm_hi_[i] = m_->jnt_range[2 * j + 1];
    }
  } else if (mocap_[0] < 0) {
    return internal_error("hand is not a mocap body");
  }
  for (const auto& c : config_.cameras) {
    const int id = mj_name2id(m_, mjOBJ_CAMERA, camera_name(c.mount));
    if (id < 0)
      return invalid_argument(std::string("camera '") + camera_name(c.mount) + "' does not exist on " + robot_->name);
    camera_ids_.push_back(id);
  }
  if (!config_.cameras.empty()) {
    ROLD_ASSIGN_OR_RETURN(renderer_, Renderer::create(m_, max_w, max_h));
  }
  return {};
}

Eigen::MatrixXd Env::arm_jacobian() const {
  std::vector<mjtNum> jp(3 * m_->nv), jr(3 * m_->nv);
  mj_jacSite(m_, d_, jp.data(), jr.data(), ee_site_[0]);
  Eigen::MatrixXd j(6, 5);
  for (int c = 0; c < 5; ++c)
    for (int r = 0; r < 3; ++r) {
      j(r, c) = jp[r * m_->nv + arm_dof_[c]];
      j(r + 3, c) = jr[r * m_->nv + arm_dof_[c]];
    }
  return j;
}

void Env::arm_ik(const Vec3& pos, double yaw) {
  const double q0[5] = {0, -0.5, 1.2, -0.7, 0};
  for (int i = 0; i < 5; ++i) d_->qpos[arm_qadr_[i]] = q0[i];
  const Quat goal = Quat(Eigen::AngleAxisd(yaw, Vec3::UnitZ()));
  for (int it = 0; it < 200; ++it) {
    mj_kinematics(m_, d_);
    mj_comPos(m_, d_);
    const Vec3 p(d_->site_xpos[3 * ee_site_[0]], d_->site_xpos[3 * ee_site_[0] + 1],
                 d_->site_xpos[3 * ee_site_[0] + 2]);
    const Quat rel = mat_to_quat(d_->site_xmat + 9 * ee_site_[0]) * kDown.inverse();
    Eigen::Matrix<double, 6, 1> e;
    e.head<3>() = pos - p;
    e.tail<3>() = rotvec_of(goal * rel.inverse());
    if (e.norm() < 1e-7) break;
    const Eigen::MatrixXd j = arm_jacobian();
    const Eigen::MatrixXd jjt = j * j.transpose() + 1e-4 * Eigen::MatrixXd::Identity(6, 6);
    const Eigen::VectorXd dq = j.transpose() * jjt.ldlt().solve(e);
    for (int i = 0; i < 5; ++i)
      d_->qpos[arm_qadr_[i]] = std::clamp(d_->qpos[arm_qadr_[i]] + dq[i], arm_lo_[i], arm_hi_[i]);
  }
  for (int i = 0; i < 5; ++i) q_target_[i] = q_prev_[i] = d_->qpos[arm_qadr_[i]];
}

void Env::apply_targets(double alpha) {
  for (int k = 0; k < n_hands_; ++k) {
    if (mocap_[k] >= 0) {
      const int mk = mocap_[k];
      Vec3 p = prev_pos_[k] + alpha * (target_pos_[k] - prev_pos_[k]);
      Quat world;
      switch (robot_->control) {
        case ControlKind::kPlanarPusher: world = Quat::Identity(); break;
        case ControlKind::kWheeledBase: {
          const double yaw = prev_base_yaw_ + alpha * (base_yaw_ - prev_base_yaw_);
          world = Quat(Eigen::AngleAxisd(yaw, Vec3::UnitZ()));
          break;
        }
        default: world = prev_rot_[k].slerp(alpha, target_rot_[k]) * kDown; break;
      }
      p -= world * site_offset_[k];
      for (int i = 0; i < 3; ++i) d_->mocap_pos[3 * mk + i] = p[i];
      d_->mocap_quat[4 * mk] = world.w(); d_->mocap_quat[4 * mk + 1] = world.x();
      d_->mocap_quat[4 * mk + 2] = world.y(); d_->mocap_quat[4 * mk + 3] = world.z();
    }
    for (int s = 0; s < 2; ++s)
      if (finger_act_[k][s] >= 0) d_->ctrl[finger_act_[k][s]] = robot_->finger_open_half * (1.0 - grip_[k]);
  }
  if (robot_->control == ControlKind::kJointArm)
    for (int i = 0; i < 5; ++i) d_->ctrl[arm_act_[i]] = q_prev_[i] + alpha * (q_target_[i] - q_prev_[i]);
}

void Env::read_ee() {
  for (int k = 0; k < n_hands_; ++k) {
    const int s = ee_site_[k];
    ee_pos_[k] = Vec3(d_->site_xpos[3 * s], d_->site_xpos[3 * s + 1], d_->site_xpos[3 * s + 2]);
    const Quat world = mat_to_quat(d_->site_xmat + 9 * s);
    const bool down = robot_->control != ControlKind::kPlanarPusher && robot_->control != ControlKind::kWheeledBase;
    ee_rot_[k] = (down ? world * kDown.inverse() : world).normalized();
  }
}

Result<Observation> Env::reset(uint64_t seed) {
  mj_resetData(m_, d_);
  Rng rng(seed);
  const std::array<Vec3, 2> start = task_->randomize(m_, d_, rng);
  grip_ = {0, 0};
  base_yaw_ = prev_base_yaw_ = 0;
  for (int k = 0; k < n_hands_; ++k) {
    target_pos_[k] = prev_pos_[k] = start[k];
    target_rot_[k] = prev_rot_[k] = Quat::Identity();
    for (int s = 0; s < 2; ++s)
      if (finger_qadr_[k][s] >= 0) d_->qpos[finger_qadr_[k][s]] = robot_->finger_open_half;
  }
  if (robot_->control == ControlKind::kWheeledBase) base_yaw_ = prev_base_yaw_ = rng.uniform(-M_PI, M_PI);
  if (robot_->control == ControlKind::kJointArm) arm_ik(start[0], 0.0);
  apply_targets(1.0);
  for (int k = 0; k < n_hands_; ++k)  // the welded hand starts where its target is
    if (hand_free_qadr_[k] >= 0) {
      for (int i = 0; i < 3; ++i) d_->qpos[hand_free_qadr_[k] + i] = d_->mocap_pos[3 * mocap_[k] + i];
      for (int i = 0; i < 4; ++i) d_->qpos[hand_free_qadr_[k] + 3 + i] = d_->mocap_quat[4 * mocap_[k] + i];
    }
  mj_forward(m_, d_);
  for (int i = 0; i < 50; ++i) {  // let objects settle under the fixed targets
    mj_step(m_, d_);
    ++substeps_;
  }
  steps_ = 0;
  max_steps_ = config_.max_steps > 0 ? config_.max_steps : static_cast<int>(std::ceil(task_->time_limit_s() * hz_));
  pause_left_ = 0;
  read_ee();
  if (robot_->control == ControlKind::kJointArm) {
    target_pos_[0] = prev_pos_[0] = ee_pos_[0];
    target_rot_[0] = prev_rot_[0] = ee_rot_[0];
  }
  return observe();
}

RobotState Env::robot_state() const {
  RobotState s;
  s.dt = 1.0 / hz_;
  s.base_pos = robot_->base_pos;
  s.base_yaw = base_yaw_;
  for (int k = 0; k < n_hands_; ++k) {
    const bool measured = robot_->control == ControlKind::kJointArm;
    s.ee_pos[k] = measured ? ee_pos_[k] : target_pos_[k];
    s.ee_rot[k] = measured ? ee_rot_[k] : target_rot_[k];
    s.grip[k] = grip_[k];
  }
  if (robot_->control == ControlKind::kJointArm) s.jacobian = arm_jacobian();
  return s;
}

Result<Command> Env::decode(std::span<const float> action) const {
  return decode_action(config_.action, action, robot_state());
}

Result<Observation> Env::step(std::span<const float> action) {
  ROLD_RETURN_IF_ERROR(advance(action));
  return observe();
}

Status Env::advance(std::span<const float> action) {
  const RobotState st = robot_state();
  ROLD_ASSIGN_OR_RETURN(Command cmd, decode_action(config_.action, action, st));
  const Vec3& lo = robot_->workspace_lo;
  const Vec3& hi = robot_->workspace_hi;
  prev_pos_ = target_pos_;
  prev_rot_ = target_rot_;
  prev_base_yaw_ = base_yaw_;
  switch (robot_->control) {
    case ControlKind::kJointArm: {
      q_prev_ = q_target_;
      for (int i = 0; i < 5; ++i)
        q_target_[i] = std::clamp(q_target_[i] + action[i] / config_.action.rot_scale / hz_, arm_lo_[i], arm_hi_[i]);
      grip_[0] = cmd.hand[0].grip;
      break;
    }
    case ControlKind::kWheeledBase: {
      const Vec3 fwd(std::cos(base_yaw_), std::sin(base_yaw_), 0);
      target_pos_[0] = (target_pos_[0] + fwd * cmd.hand[0].dpos.x()).cwiseMax(lo).cwiseMin(hi);
      target_pos_[0].z() = prev_pos_[0].z();
      base_yaw_ += cmd.hand[0].drot.z();
      break;
    }
    case ControlKind::kPlanarPusher:
      target_pos_[0] = (target_pos_[0] + Vec3(cmd.hand[0].dpos.x(), cmd.hand[0].dpos.y(), 0)).cwiseMax(lo).cwiseMin(hi);
      break;
    default:
      for (int k = 0; k < n_hands_; ++k) {
        target_pos_[k] = (target_pos_[k] + cmd.hand[k].dpos).cwiseMax(lo).cwiseMin(hi);
        target_rot_[k] = limit_tilt((euler_to_quat(cmd.hand[k].drot) * target_rot_[k]).normalized(), 0.6);
        grip_[k] = cmd.hand[k].grip;
      }
      break;
  }
  for (int i = 1; i <= n_sub_; ++i) {
    apply_targets(static_cast<double>(i) / n_sub_);
    mj_step(m_, d_);
  }
  substeps_ += n_sub_;
  ++steps_;
  read_ee();
  task_->after_step(task_state());
  return Status();
}

TaskState Env::task_state() const {
  TaskState s;
  s.m = m_;
  s.d = d_;
  s.hz = hz_;
  for (int k = 0; k < n_hands_; ++k) {
    s.ee_pos[k] = ee_pos_[k];
    s.ee_yaw[k] = robot_->control == ControlKind::kWheeledBase ? base_yaw_ : quat_to_euler(ee_rot_[k]).z();
    s.grip[k] = grip_[k];
  }
  return s;
}

bool Env::success() const { return task_->success(task_state()); }

std::vector<float> Env::expert_action(const ExpertNoise& noise, Rng& rng, bool* finished) {
  const TaskState ts = task_state();
  const ExpertTarget tgt = task_->expert(ts);
  if (finished) *finished = tgt.finished;
  last_phase_ = tgt.phase;
  const RobotState st = robot_state();
  const double dmax = robot_->max_speed / hz_;
  const double rmax = robot_->max_yaw_rate / hz_;
  bool pause = false;
  if (pause_left_ > 0) {
    --pause_left_;
    pause = true;
  } else if (noise.pause_prob > 0 && rng.bernoulli(noise.pause_prob)) {
    pause_left_ = rng.uniform_int(std::max(1, static_cast<int>(0.6 * hz_)));
    pause = true;
  }
  Command cmd;
  for (int k = 0; k < n_hands_; ++k) {
    HandCommand& h = cmd.hand[k];
    h.grip = tgt.hand[k].grip;
    const Vec3 n(rng.normal(), rng.normal(), rng.normal());
    const Vec3 nr(rng.normal(), rng.normal(), rng.normal());
    if (robot_->control == ControlKind::kWheeledBase) {
      const Vec3 to = tgt.hand[0].pos - st.ee_pos[0];
      const double dist = to.head<2>().norm();
      const double err = wrap_angle(std::atan2(to.y(), to.x()) - base_yaw_);
      const double omega = std::clamp(2.5 * err, -robot_->max_yaw_rate, robot_->max_yaw_rate);
      const double v = std::fabs(err) < 0.6 ? std::min(robot_->max_speed, 1.5 * dist) * std::cos(err) : 0.0;
      h.dpos = Vec3(v / hz_ + noise.sigma * dmax * n.x(), 0, 0);
      h.drot = Vec3(0, 0, omega / hz_ + noise.rot_sigma * nr.z());
      if (pause) h.dpos.setZero(), h.drot.setZero();
      continue;
    }
    h.dpos = clip_norm(tgt.hand[k].pos - st.ee_pos[k], dmax * std::clamp(tgt.hand[k].speed, 0.05, 1.0)) +
             noise.sigma * dmax * n;
    const Quat goal(Eigen::AngleAxisd(tgt.hand[k].yaw, Vec3::UnitZ()));
    Vec3 err = quat_to_euler(goal * st.ee_rot[k].inverse());
    for (int i = 0; i < 3; ++i) err[i] = std::clamp(err[i], -rmax, rmax) + noise.rot_sigma * nr[i];
    h.drot = err;
    if (robot_->control == ControlKind::kPlanarPusher) {
      h.dpos.z() = 0;
      h.drot.setZero();
    }
    if (config_.action.kind == ActionKind::kDeltaPos) h.drot.setZero();
    if (pause) {
      h.dpos.setZero();
      h.drot.setZero();
      h.grip = st.grip[k];
    }
  }
  return encode_action(config_.action, cmd, st);
}

Result<Observation> Env::observe() {
  Observation o;
  for (size_t i = 0; i < config_.cameras.size(); ++i) {
    Image img;
    ROLD_RETURN_IF_ERROR(renderer_->render(m_, d_, camera_ids_[i], config_.cameras[i].width,
                                           config_.cameras[i].height, &img));
    ++frames_;
    o.images.push_back(std::move(img));
  }
  const TaskState ts = task_state();
  for (int k = 0; k < n_hands_; ++k) {
    const std::string p = k == 0 ? "" : "1";
    const Vec3& e = ee_pos_[k];
    Quat q = ee_rot_[k];
    if (q.w() < 0) q.coeffs() *= -1;
    o.low_dim["ee" + p + "_pos"] = {e.x(), e.y(), e.z()};
    o.low_dim["ee" + p + "_quat"] = {q.x(), q.y(), q.z(), q.w()};
    const Vec3 eul = quat_to_euler(q);
    o.low_dim["ee" + p + "_euler"] = {eul.x(), eul.y(), eul.z()};
    if (finger_qadr_[k][0] >= 0) {
      const double a = d_->qpos[finger_qadr_[k][0]], b = d_->qpos[finger_qadr_[k][1]];
      o.low_dim["gripper" + p + "_qpos"] = {a, -b};
      o.low_dim["gripper" + p + "_width"] = {a + b};
    }
  }
  if (robot_->control == ControlKind::kJointArm) {
    std::vector<double> q(5);
    for (int i = 0; i < 5; ++i) q[i] = d_->qpos[arm_qadr_[i]];
    o.low_dim["joint_pos"] = q;
  }
  if (robot_->control == ControlKind::kWheeledBase)
    o.low_dim["base_pose"] = {ee_pos_[0].x(), ee_pos_[0].y(), wrap_angle(base_yaw_)};
  o.low_dim["object"] = task_->object_state(ts);
  return o;
}

std::vector<double> Env::flat_state() const {
  std::vector<double> s;
  s.reserve(1 + m_->nq + m_->nv);
  s.push_back(d_->time);
  s.insert(s.end(), d_->qpos, d_->qpos + m_->nq);
  s.insert(s.end(), d_->qvel, d_->qvel + m_->nv);
  return s;
}

}  // namespace rold::sim
