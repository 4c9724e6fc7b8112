// What the task classes share (internal to tools/sim/src): colors, MJCF snippets, MuJoCo state
// access, the waypoint scripts, sampling regions (defined in task_common.cc), BaseTask, and
// one factory per task class. The classes live by family: tasks_motion.cc (reach, push,
// navigate), tasks_pick.cc (lift, pick-place, stack, can, insertion, bimanual lift),
// tasks_fixtures.cc (button, drawer, door), tasks_assembly.cc (square nut, round ring, hammer),
// tasks_bin.cc (bin picking); task.cc names the families and makes them.
#pragma once

#include <algorithm>
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "rold/sim/task.h"

namespace rold::sim::detail {

// ---- colors and MJCF snippets ---------------------------------------------------------

struct Color {
  const char* name;
  float r, g, b;
};
inline constexpr Color kColors[] = {{"red", 0.85f, 0.15f, 0.12f},  {"green", 0.15f, 0.7f, 0.2f},
                                    {"blue", 0.15f, 0.3f, 0.85f},  {"yellow", 0.9f, 0.8f, 0.1f},
                                    {"purple", 0.55f, 0.2f, 0.7f}, {"orange", 0.95f, 0.5f, 0.1f}};
inline constexpr int kNumColors = 6;

// A number as the MJCF text writes it (%.5g).
std::string f5(double v);
std::string rgb(const Color& c, float a = 1.0f);  // "r g b a" for an rgba attribute

// t with {obj} and {goal} replaced by the episode's words.
std::string fill(std::string t, const std::string& obj, const std::string& goal = "");

// A free box of half size `half` resting on the table, its joint named as its body.
std::string block_xml(const std::string& name, double half, const std::string& rgba, double mass = 0.05);
// A flat disc on the table that nothing collides with.
std::string marker_xml(const std::string& name, const std::string& rgba, double radius = 0.03);

// ---- MuJoCo state ------------------------------------------------------------------------

// A body's world position and orientation, and the yaw of an orientation.
Vec3 xpos(const mjData* d, int body);
Quat xquat(const mjData* d, int body);
double yaw_of(const Quat& q);
// The grasp yaw for a box of yaw psi: the nearest equivalent face, in (-pi/4, pi/4].
double box_grasp_yaw(double psi);
// The position of a slide or hinge joint.
double jq(const mjModel* m, const mjData* d, int joint);

// Places a free body at p (its resting height) with the given yaw, 1 mm up; it drops the
// millimetre while the scene settles.
void set_free(const mjModel* m, mjData* d, int joint, const Vec3& p, double yaw);
void set_body(mjModel* m, int body, const Vec3& p);  // a fixed body's position, in the model

// The id of a named object of the scene; internal_error naming it when there is none.
Result<int> id_of(const mjModel* m, int type, const std::string& name);

// Appends p's x, y, z (q's w, x, y, z) to an object state.
void push3(std::vector<double>* v, const Vec3& p);
void push4(std::vector<double>* v, const Quat& q);

// ---- the experts' scripts and the sampling of scenes -----------------------------------

// A waypoint script: a phase counter and the number of steps spent in the phase.
struct Script {
  int phase = 0;
  int steps = 0;
  void next() {
    ++phase;
    steps = 0;
  }
  void reset() {
    phase = 0;
    steps = 0;
  }
};

// Whether a hand is within tol of a target position (yaw).
bool reached(const TaskState& s, int hand, const Vec3& target, double tol);
bool yaw_reached(const TaskState& s, int hand, double yaw, double tol);

// Control steps for `seconds`, at least 2.
int hold_steps(const TaskState& s, double seconds);

// The task's sampling region of the table, inside the robot's workspace.
struct Region {
  double x0, x1, y0, y1;
  Vec3 sample(Rng& rng, double z) const { return Vec3(rng.uniform(x0, x1), rng.uniform(y0, y1), z); }
};
Region table_region(const EmbodimentSpec& e, double margin);

// Samples n points in the region, pairwise at least min_dist apart in xy.
std::vector<Vec3> sample_apart(Rng& rng, const Region& r, int n, double min_dist, double z);

// Shared "grasp an object, optionally carry it, release" script for one hand.
struct PickScript {
  Script sc;
  // Returns the target; sets *done when the script has finished.
  HandTarget step(const TaskState& s, int hand, const Vec3& obj, double yaw, double grasp_z, bool carry,
                  const Vec3& place, double carry_z, bool* done);
  void reset() { sc.reset(); }
  Vec3 lift_from_ = Vec3::Zero();
  double carry_yaw_ = 0;
};

// Where the hands start: a random point above the table, inside the workspace; the second
// hand mirrored in y.
std::array<Vec3, 2> hand_start(const EmbodimentSpec& e, Rng& rng);

// ---- the base of every task -----------------------------------------------------------

class BaseTask : public Task {
 public:
  explicit BaseTask(const TaskContext& c) : ctx_(c), e_(*c.robot) {}

 protected:
  double max_yaw() const { return ctx_.yaw_control ? 0.7 : 0.25; }
  double block_half() const { return std::min(0.022, 0.62 * e_.finger_open_half); }
  void pick_instruction(Rng& rng, const std::string& obj, const std::string& goal = "") {
    words_obj_ = obj;
    words_goal_ = goal;
    const auto p = paraphrases();
    instruction_ = p[rng.uniform_int(static_cast<int>(p.size()))];
  }
  std::vector<std::string> fill_all(const std::vector<std::string>& templates) const {
    std::vector<std::string> out;
    for (const auto& t : templates) out.push_back(fill(t, words_obj_, words_goal_));
    return out;
  }
  TaskContext ctx_;
  const EmbodimentSpec& e_;
  std::string words_obj_, words_goal_;
};

// ---- the task families' factories, one per file -------------------------------------------
// Each makes the tasks of its file's families and returns nullptr for any other family.
std::unique_ptr<Task> make_motion_task(TaskFamily f, const TaskContext& c);   // reach, push, navigate
std::unique_ptr<Task> make_pick_task(TaskFamily f, const TaskContext& c);     // lift .. insertion, bimanual lift
std::unique_ptr<Task> make_fixture_task(TaskFamily f, const TaskContext& c);  // button, drawer, door
std::unique_ptr<Task> make_assembly_task(TaskFamily f, const TaskContext& c);  // nut on a peg, ring on a peg, hammer
std::unique_ptr<Task> make_bin_task(TaskFamily f, const TaskContext& c);       // bin picking

}  // namespace rold::sim::detail
