// The closed-loop environment: one embodiment doing one task family, driven through one
// action space, with offscreen cameras. reset(seed) -> observation, step(action) ->
// observation, success(), a step limit; plus the scripted expert for demonstrations.
//
// Determinism: the same config and seed give the same observations, actions and images.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include <mujoco/mujoco.h>

#include "rold/sim/embodiment.h"
#include "rold/sim/renderer.h"
#include "rold/sim/rng.h"
#include "rold/sim/task.h"

namespace rold::sim {

struct CameraRequest {
  CameraMount mount = CameraMount::kFront;
  int height = 128, width = 128;
};

struct EnvConfig {
  std::string embodiment = "sim_panda";
  TaskFamily task = TaskFamily::kLift;
  ActionSpec action;                  // must suit the embodiment's control kind
  double control_hz = 0;              // 0: the embodiment's default
  std::vector<CameraRequest> cameras; // empty: no rendering
  int max_steps = 0;                  // control steps per episode; 0: the task's time limit
};

// Expert noise, in units of the per-step motion limit (PH: ~0.05; MH: mixed per episode).
struct ExpertNoise {
  double sigma = 0.05;        // Gaussian noise on every motion dimension
  double pause_prob = 0.0;    // per step, the chance to hold still for a few steps
  double rot_sigma = 0.02;    // radians per step on roll/pitch/yaw
};

struct Observation {
  std::vector<Image> images;                       // one per CameraRequest, same order
  std::map<std::string, std::vector<double>> low_dim;
  // keys: ee_pos(3) ee_quat(4, x y z w, relative to fingers-down) ee_euler(3) gripper_qpos(2)
  //       gripper_width(1) joint_pos(5, arm) base_pose(3: x y yaw, base) object(task)
  //       ee1_* / gripper1_* for the second hand (bi-manual)
};

class Env {
 public:
  static Result<std::unique_ptr<Env>> create(const EnvConfig& config);
  ~Env();
  Env(const Env&) = delete;
  Env& operator=(const Env&) = delete;

  Result<Observation> reset(uint64_t seed);
  // Applies one action (the config's action space) for one control period.
  Result<Observation> step(std::span<const float> action);
  // step without the observation: no frame rendered. A closed loop that executes several
  // actions of a chunk renders only where the policy looks (observe()); the physics, and so
  // the next observation, are the same as step's.
  Status advance(std::span<const float> action);
  // The observation of the current state (what reset and step return).
  Result<Observation> observe();
  bool success() const;
  int steps() const { return steps_; }
  int max_steps() const { return max_steps_; }
  bool done() const { return steps_ >= max_steps_; }
  const std::string& instruction() const { return task_->instruction(); }
  std::vector<std::string> paraphrases() const { return task_->paraphrases(); }

  // The scripted expert's action for the current state (config's action space), with noise
  // drawn from rng. *finished is set when the script has nothing left to do.
  std::vector<float> expert_action(const ExpertNoise& noise, Rng& rng, bool* finished);
  int expert_phase() const { return last_phase_; }

  // The canonical command that an action would execute now (for tests and ingest checks).
  Result<Command> decode(std::span<const float> action) const;
  RobotState robot_state() const;

  const EnvConfig& config() const { return config_; }
  const EmbodimentSpec& robot() const { return *robot_; }
  double control_hz() const { return hz_; }
  const mjModel* model() const { return m_; }
  const mjData* data() const { return d_; }
  // Flattened physics state (time, qpos, qvel), the robomimic "states" row.
  std::vector<double> flat_state() const;
  // Rendering throughput counters.
  long frames_rendered() const { return frames_; }
  long physics_steps() const { return substeps_; }

 private:
  Env() = default;
  Status build();
  TaskState task_state() const;
  void read_ee();
  void apply_targets(double alpha);
  void arm_ik(const Vec3& pos, double yaw);
  Eigen::MatrixXd arm_jacobian() const;

  EnvConfig config_;
  const EmbodimentSpec* robot_ = nullptr;
  std::unique_ptr<Task> task_;
  mjModel* m_ = nullptr;
  mjData* d_ = nullptr;
  std::unique_ptr<Renderer> renderer_;
  std::vector<int> camera_ids_;
  double hz_ = 10;
  int n_sub_ = 50;
  int steps_ = 0, max_steps_ = 100;
  int n_hands_ = 1;
  // ids
  int mocap_[2] = {-1, -1};
  int hand_free_qadr_[2] = {-1, -1};
  int ee_site_[2] = {-1, -1};
  int finger_act_[2][2] = {{-1, -1}, {-1, -1}};
  int finger_qadr_[2][2] = {{-1, -1}, {-1, -1}};
  int arm_qadr_[5] = {}, arm_dof_[5] = {}, arm_act_[5] = {};
  double arm_lo_[5] = {}, arm_hi_[5] = {};
  Vec3 site_offset_[2];  // ee site in the hand body frame
  // commanded state
  std::array<Vec3, 2> target_pos_, prev_pos_;  // ee site targets (mocap kinds)
  std::array<Quat, 2> target_rot_, prev_rot_;  // relative to fingers-down
  std::array<double, 2> grip_{0, 0};
  double base_yaw_ = 0, prev_base_yaw_ = 0;
  Eigen::Matrix<double, 5, 1> q_target_, q_prev_;
  // measured
  std::array<Vec3, 2> ee_pos_;
  std::array<Quat, 2> ee_rot_;
  int pause_left_ = 0;
  int last_phase_ = 0;
  long frames_ = 0, substeps_ = 0;
};

// The default action space of an embodiment (what rollouts use unless told otherwise).
ActionSpec default_action_spec(const EmbodimentSpec& robot);

}  // namespace rold::sim
