// Task families: the objects a task adds to the scene, how they are randomized per episode,
// the instruction (several paraphrases), success measured from the simulator state, and a
// scripted expert that plans waypoints on the true state.
#pragma once

#include <array>
#include <memory>
#include <string>
#include <vector>

#include <mujoco/mujoco.h>

#include "rold/sim/embodiment.h"
#include "rold/sim/rng.h"

namespace rold::sim {

enum class TaskFamily {
  kReach, kPush, kPickPlace, kLift, kPressButton, kOpenDrawer, kOpenDoor, kStack,
  kPickPlaceCan, kInsertion,   // downstream suite (with kLift, kPressButton, kOpenDrawer)
  kNavigate,                   // wheeled base only
  kBimanualLift,               // bi-manual only
  kNutAssemblySquare, kAssembly, kHammer, kBinPicking,  // downstream suite: square, assembly, hammer, bin
};
const char* task_family_name(TaskFamily family);
Result<TaskFamily> parse_task_family(const std::string& name);
std::vector<TaskFamily> all_task_families();
bool task_supported(TaskFamily family, ControlKind control);

// What the expert wants a hand to do this control step.
struct HandTarget {
  Vec3 pos = Vec3::Zero();  // ee site (between the fingertips), world
  double yaw = 0.0;         // about world z, relative to "fingers down"
  double grip = 0.0;        // 0 open, 1 closed
  double speed = 1.0;       // fraction of the embodiment's speed limit
};
struct ExpertTarget {
  std::array<HandTarget, 2> hand;
  bool finished = false;    // the script has nothing left to do
  int phase = 0;            // the script's phase (for logs and tests)
};

// The true state the expert and the success check read.
struct TaskState {
  const mjModel* m = nullptr;
  const mjData* d = nullptr;
  std::array<Vec3, 2> ee_pos{Vec3::Zero(), Vec3::Zero()};
  std::array<double, 2> ee_yaw{0.0, 0.0};
  std::array<double, 2> grip{0.0, 0.0};  // commanded closedness
  double hz = 10.0;
};

class Task {
 public:
  virtual ~Task() = default;
  virtual TaskFamily family() const = 0;
  // Bodies to put inside <worldbody>.
  virtual std::string objects_xml() const = 0;
  // Looks up the ids of its bodies/joints in the compiled model.
  virtual Status bind(const mjModel* m) = 0;
  // Places objects (free joints in d->qpos, fixtures in m->body_pos) and picks the
  // instruction; called after mj_resetData, before mj_forward. Returns where the hands start.
  virtual std::array<Vec3, 2> randomize(mjModel* m, mjData* d, Rng& rng) = 0;
  virtual bool success(const TaskState& s) const = 0;
  // Called after every control step (latching tasks, e.g. a pressed button, record it here).
  virtual void after_step(const TaskState&) {}
  virtual ExpertTarget expert(const TaskState& s) = 0;
  virtual double time_limit_s() const = 0;
  // Task-specific low-dimensional object state (positions, joint angles).
  virtual std::vector<double> object_state(const TaskState& s) const = 0;
  const std::string& instruction() const { return instruction_; }
  // All paraphrase templates of this task (with their object words filled in per episode).
  virtual std::vector<std::string> paraphrases() const = 0;

 protected:
  std::string instruction_;
};

struct TaskContext {
  const EmbodimentSpec* robot = nullptr;
  bool yaw_control = true;  // the action space can rotate the hand
};
Result<std::unique_ptr<Task>> make_task(TaskFamily family, const TaskContext& context);

}  // namespace rold::sim
