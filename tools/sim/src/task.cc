#include "rold/sim/task.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "rold/sim/scene.h"

namespace rold::sim {

const char* task_family_name(TaskFamily f) {
  switch (f) {
    case TaskFamily::kReach: return "reach";
    case TaskFamily::kPush: return "push";
    case TaskFamily::kPickPlace: return "pick_place";
    case TaskFamily::kLift: return "lift";
    case TaskFamily::kPressButton: return "press_button";
    case TaskFamily::kOpenDrawer: return "open_drawer";
    case TaskFamily::kOpenDoor: return "open_door";
    case TaskFamily::kStack: return "stack";
    case TaskFamily::kPickPlaceCan: return "pick_place_can";
    case TaskFamily::kInsertion: return "insertion";
    case TaskFamily::kNavigate: return "navigate";
    case TaskFamily::kBimanualLift: return "bimanual_lift";
  }
  return "?";
}

std::vector<TaskFamily> all_task_families() {
  return {TaskFamily::kReach,       TaskFamily::kPush,         TaskFamily::kPickPlace, TaskFamily::kLift,
          TaskFamily::kPressButton, TaskFamily::kOpenDrawer,   TaskFamily::kOpenDoor,  TaskFamily::kStack,
          TaskFamily::kPickPlaceCan, TaskFamily::kInsertion,   TaskFamily::kNavigate,  TaskFamily::kBimanualLift};
}

Result<TaskFamily> parse_task_family(const std::string& name) {
  for (TaskFamily f : all_task_families())
    if (name == task_family_name(f)) return f;
  return invalid_argument("unknown task '" + name + "'");
}

bool task_supported(TaskFamily f, ControlKind c) {
  switch (c) {
    case ControlKind::kWheeledBase: return f == TaskFamily::kNavigate;
    case ControlKind::kBimanual: return f == TaskFamily::kBimanualLift;
    case ControlKind::kPlanarPusher: return f == TaskFamily::kReach || f == TaskFamily::kPush;
    case ControlKind::kMocapHand:
    case ControlKind::kJointArm: return f != TaskFamily::kNavigate && f != TaskFamily::kBimanualLift;
  }
  return false;
}

namespace {

struct Color {
  const char* name;
  float r, g, b;
};
constexpr Color kColors[] = {{"red", 0.85f, 0.15f, 0.12f},   {"green", 0.15f, 0.7f, 0.2f},
                             {"blue", 0.15f, 0.3f, 0.85f},   {"yellow", 0.9f, 0.8f, 0.1f},
                             {"purple", 0.55f, 0.2f, 0.7f},  {"orange", 0.95f, 0.5f, 0.1f}};
constexpr int kNumColors = 6;

std::string f5(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.5g", v);
  return b;
}
std::string rgb(const Color& c, float a = 1.0f) {
  return f5(c.r) + " " + f5(c.g) + " " + f5(c.b) + " " + f5(a);
}

std::string fill(std::string t, const std::string& obj, const std::string& goal = "") {
  auto rep = [&](const std::string& key, const std::string& val) {
    for (size_t p; (p = t.find(key)) != std::string::npos;) t.replace(p, key.size(), val);
  };
  rep("{obj}", obj);
  rep("{goal}", goal);
  return t;
}

Vec3 xpos(const mjData* d, int body) { return Vec3(d->xpos[3 * body], d->xpos[3 * body + 1], d->xpos[3 * body + 2]); }
Quat xquat(const mjData* d, int body) {
  return Quat(d->xquat[4 * body], d->xquat[4 * body + 1], d->xquat[4 * body + 2], d->xquat[4 * body + 3]);
}
double yaw_of(const Quat& q) { return quat_to_euler(q).z(); }
// The grasp yaw for a box of yaw psi: the nearest equivalent face, in (-pi/4, pi/4].
double box_grasp_yaw(double psi) {
  double a = std::fmod(psi, M_PI / 2);
  if (a > M_PI / 4) a -= M_PI / 2;
  if (a <= -M_PI / 4) a += M_PI / 2;
  return a;
}
double jq(const mjModel* m, const mjData* d, int joint) { return d->qpos[m->jnt_qposadr[joint]]; }

// Places a free body at p (its resting height) with the given yaw, 1 mm up: a box spawned with
// its face exactly on the table's gave MuJoCo 2.2's box-box test a bogus contact 0.5-0.9 m
// deep now and then, which shot the block off the table during the settling steps (3 of 50
// stack episodes failed that way). It drops the millimetre while the scene settles.
void set_free(const mjModel* m, mjData* d, int joint, const Vec3& p, double yaw) {
  const int a = m->jnt_qposadr[joint];
  const Quat q(Eigen::AngleAxisd(yaw, Vec3::UnitZ()));
  d->qpos[a] = p.x(); d->qpos[a + 1] = p.y(); d->qpos[a + 2] = p.z() + 0.001;
  d->qpos[a + 3] = q.w(); d->qpos[a + 4] = q.x(); d->qpos[a + 5] = q.y(); d->qpos[a + 6] = q.z();
}
void set_body(mjModel* m, int body, const Vec3& p) {
  m->body_pos[3 * body] = p.x(); m->body_pos[3 * body + 1] = p.y(); m->body_pos[3 * body + 2] = p.z();
}

Result<int> id_of(const mjModel* m, int type, const std::string& name) {
  const int id = mj_name2id(m, type, name.c_str());
  if (id < 0) return internal_error("scene has no '" + name + "'");
  return id;
}

void push3(std::vector<double>* v, const Vec3& p) { v->insert(v->end(), {p.x(), p.y(), p.z()}); }
void push4(std::vector<double>* v, const Quat& q) { v->insert(v->end(), {q.w(), q.x(), q.y(), q.z()}); }

// A waypoint script: a phase counter and the number of steps spent in the phase.
struct Script {
  int phase = 0;
  int steps = 0;
  void next() { ++phase; steps = 0; }
  void reset() { phase = 0; steps = 0; }
};

bool reached(const TaskState& s, int hand, const Vec3& target, double tol) {
  return (s.ee_pos[hand] - target).norm() < tol;
}
bool yaw_reached(const TaskState& s, int hand, double yaw, double tol) {
  return std::fabs(wrap_angle(s.ee_yaw[hand] - yaw)) < tol;
}

int hold_steps(const TaskState& s, double seconds) { return std::max(2, static_cast<int>(std::ceil(seconds * s.hz))); }

// The task's sampling region of the table, inside the robot's workspace.
struct Region {
  double x0, x1, y0, y1;
  Vec3 sample(Rng& rng, double z) const { return Vec3(rng.uniform(x0, x1), rng.uniform(y0, y1), z); }
};
Region table_region(const EmbodimentSpec& e, double margin) {
  return {std::max(e.workspace_lo.x(), -0.2) + margin, std::min(e.workspace_hi.x(), 0.2) - margin,
          std::max(e.workspace_lo.y(), -0.24) + margin, std::min(e.workspace_hi.y(), 0.24) - margin};
}

// Samples n points in the region, pairwise at least min_dist apart in xy.
std::vector<Vec3> sample_apart(Rng& rng, const Region& r, int n, double min_dist, double z) {
  std::vector<Vec3> pts;
  for (int attempt = 0; attempt < 1000 && static_cast<int>(pts.size()) < n; ++attempt) {
    Vec3 p = r.sample(rng, z);
    bool ok = true;
    for (const auto& q : pts)
      if ((p - q).head<2>().norm() < min_dist) ok = false;
    if (ok) pts.push_back(p);
    if (attempt == 999) pts.push_back(p);  // the region is too small: accept (never hit in practice)
  }
  return pts;
}

std::string block_xml(const std::string& name, double half, const std::string& rgba, double mass = 0.05) {
  return "<body name=\"" + name + "\" pos=\"0 0 " + f5(half) + "\"><freejoint name=\"" + name +
         "\"/><geom type=\"box\" size=\"" + f5(half) + " " + f5(half) + " " + f5(half) + "\" rgba=\"" + rgba +
         "\" mass=\"" + f5(mass) + "\" friction=\"1.2 0.01 0.001\" condim=\"4\"/></body>\n";
}
std::string marker_xml(const std::string& name, const std::string& rgba, double radius = 0.03) {
  return "<body name=\"" + name + "\" pos=\"0 0 0.001\"><geom type=\"cylinder\" size=\"" + f5(radius) +
         " 0.001\" rgba=\"" + rgba + "\" contype=\"0\" conaffinity=\"0\"/></body>\n";
}

// Shared "grasp an object, optionally carry it, release" script for one hand.
struct PickScript {
  Script sc;
  // Returns the target; sets *done when the script has finished.
  HandTarget step(const TaskState& s, int hand, const Vec3& obj, double yaw, double grasp_z, bool carry,
                  const Vec3& place, double carry_z, bool* done) {
    HandTarget t;
    t.yaw = yaw;
    const Vec3 above(obj.x(), obj.y(), grasp_z + 0.08);
    const Vec3 grasp(obj.x(), obj.y(), grasp_z);
    ++sc.steps;
    switch (sc.phase) {
      case 0:
        t.pos = above; t.grip = 0;
        if (reached(s, hand, above, 0.012) && yaw_reached(s, hand, yaw, 0.08)) sc.next();
        break;
      case 1:
        t.pos = grasp; t.grip = 0;
        if (reached(s, hand, grasp, 0.007)) sc.next();
        if (sc.steps > 8 * s.hz) sc.reset();  // stuck: try again from above
        break;
      case 2:
        t.pos = grasp; t.grip = 1;
        if (sc.steps >= hold_steps(s, 0.4)) { sc.next(); lift_from_ = grasp; }
        break;
      case 3:
        t.pos = Vec3(lift_from_.x(), lift_from_.y(), carry_z); t.grip = 1;
        if (reached(s, hand, t.pos, 0.02)) sc.next();
        break;
      case 4:
        if (!carry) { t.pos = Vec3(lift_from_.x(), lift_from_.y(), carry_z); t.grip = 1; *done = true; break; }
        t.pos = Vec3(place.x(), place.y(), carry_z); t.grip = 1;
        if (reached(s, hand, t.pos, 0.01)) sc.next();
        break;
      case 5:
        t.pos = place; t.grip = 1;
        if (reached(s, hand, place, 0.007)) sc.next();
        break;
      case 6:
        t.pos = place; t.grip = 0;
        if (sc.steps >= hold_steps(s, 0.3)) sc.next();
        break;
      default:
        t.pos = place + Vec3(0, 0, 0.08); t.grip = 0;
        *done = reached(s, hand, t.pos, 0.02);
        break;
    }
    if (sc.phase >= 3) t.yaw = carry_yaw_;
    else carry_yaw_ = yaw;
    return t;
  }
  void reset() { sc.reset(); }
  Vec3 lift_from_ = Vec3::Zero();
  double carry_yaw_ = 0;
};

std::array<Vec3, 2> hand_start(const EmbodimentSpec& e, Rng& rng) {
  Vec3 p(rng.uniform(-0.12, 0.0), rng.uniform(-0.08, 0.08), rng.uniform(0.16, 0.22));
  p = p.cwiseMax(e.workspace_lo).cwiseMin(e.workspace_hi);
  return {p, Vec3(p.x(), -p.y(), p.z())};
}

// ---------------------------------------------------------------------------------

class BaseTask : public Task {
 public:
  explicit BaseTask(const TaskContext& c) : ctx_(c), e_(*c.robot) {}

 protected:
  double max_yaw() const { return ctx_.yaw_control ? 0.7 : 0.25; }
  double block_half() const { return std::min(0.022, 0.62 * e_.finger_open_half); }
  void pick_instruction(Rng& rng, const std::string& obj, const std::string& goal = "") {
    words_obj_ = obj; words_goal_ = goal;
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

// ---- reach --------------------------------------------------------------------------

class ReachTask : public BaseTask {
 public:
  using BaseTask::BaseTask;
  TaskFamily family() const override { return TaskFamily::kReach; }
  bool planar() const { return e_.control == ControlKind::kPlanarPusher; }
  std::string objects_xml() const override {
    std::string s;
    for (int i = 0; i < 3; ++i) {
      if (planar())
        s += marker_xml("target" + std::to_string(i), rgb(kColors[i], 1), 0.03);
      else
        s += "<body name=\"target" + std::to_string(i) + "\" pos=\"0 0 0.1\"><geom type=\"sphere\" size=\"0.02\" rgba=\"" +
             rgb(kColors[i], 1) + "\" contype=\"0\" conaffinity=\"0\"/></body>\n";
    }
    return s;
  }
  Status bind(const mjModel* m) override {
    for (int i = 0; i < 3; ++i) {
      ROLD_ASSIGN_OR_RETURN(target_[i], id_of(m, mjOBJ_BODY, "target" + std::to_string(i)));
    }
    return {};
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData*, Rng& rng) override {
    const Region r = table_region(e_, 0.04);
    const auto pts = sample_apart(rng, r, 3, 0.09, 0.0);
    for (int i = 0; i < 3; ++i) {
      Vec3 p = pts[i];
      p.z() = planar() ? 0.001 : rng.uniform(0.05, std::min(0.2, e_.workspace_hi.z() - 0.03));
      set_body(m, target_[i], p);
      goal_[i] = planar() ? Vec3(p.x(), p.y(), e_.workspace_lo.z()) : p;
    }
    which_ = rng.uniform_int(3);
    pick_instruction(rng, kColors[which_].name);
    auto start = hand_start(e_, rng);
    if (planar()) start[0] = Vec3(rng.uniform(r.x0, r.x1), rng.uniform(r.y0, r.y1), e_.workspace_lo.z());
    return start;
  }
  double dist(const TaskState& s) const {
    return planar() ? (s.ee_pos[0] - goal_[which_]).head<2>().norm() : (s.ee_pos[0] - goal_[which_]).norm();
  }
  bool success(const TaskState& s) const override { return dist(s) < 0.025; }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    t.hand[0].pos = goal_[which_];
    t.hand[0].grip = 0;
    t.finished = dist(s) < 0.008;
    return t;
  }
  double time_limit_s() const override { return 8; }
  std::vector<double> object_state(const TaskState& s) const override {
    std::vector<double> v;
    push3(&v, goal_[which_]);
    push3(&v, goal_[which_] - s.ee_pos[0]);
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    if (planar())
      return fill_all({"move the pusher to the {obj} dot", "slide to the {obj} circle", "go to the {obj} spot",
                       "push your tip onto the {obj} marker"});
    return fill_all({"reach the {obj} ball", "move the gripper to the {obj} sphere", "touch the {obj} target",
                     "go to the {obj} marker", "put your hand on the {obj} ball"});
  }

 private:
  int target_[3] = {};
  Vec3 goal_[3];
  int which_ = 0;
};

// ---- push ---------------------------------------------------------------------------

class PushTask : public BaseTask {
 public:
  using BaseTask::BaseTask;
  TaskFamily family() const override { return TaskFamily::kPush; }
  bool planar() const { return e_.control == ControlKind::kPlanarPusher; }
  double half() const { return 0.025; }
  std::string objects_xml() const override {
    return block_xml("obj", half(), rgb(kColors[color_]), 0.1) + marker_xml("goal", "0.95 0.95 0.95 1", 0.035);
  }
  Status bind(const mjModel* m) override {
    ROLD_ASSIGN_OR_RETURN(obj_, id_of(m, mjOBJ_BODY, "obj"));
    ROLD_ASSIGN_OR_RETURN(obj_joint_, id_of(m, mjOBJ_JOINT, "obj"));
    ROLD_ASSIGN_OR_RETURN(goal_body_, id_of(m, mjOBJ_BODY, "goal"));
    return {};
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData* d, Rng& rng) override {
    const Region r = table_region(e_, 0.05);
    Vec3 b, g;
    for (int k = 0; k < 200; ++k) {
      b = r.sample(rng, half());
      g = r.sample(rng, 0.001);
      const double dist = (g - b).head<2>().norm();
      if (dist > 0.1 && dist < 0.2) break;
    }
    set_free(m, d, obj_joint_, b, rng.uniform(-0.3, 0.3));
    set_body(m, goal_body_, g);
    goal_ = g;
    sc_.reset();
    pick_instruction(rng, std::string(kColors[color_].name) + " block", "white circle");
    auto start = hand_start(e_, rng);
    if (planar()) {
      const Vec3 dir = (g - b).normalized();
      const Vec3 perp(-dir.y(), dir.x(), 0);
      start[0] = b - dir * rng.uniform(0.1, 0.14) + perp * rng.uniform(-0.04, 0.04);
      start[0].z() = e_.workspace_lo.z();
      start[0] = start[0].cwiseMax(e_.workspace_lo).cwiseMin(e_.workspace_hi);
    }
    return start;
  }
  Vec3 obj_pos(const TaskState& s) const { return xpos(s.d, obj_); }
  bool success(const TaskState& s) const override { return (obj_pos(s) - goal_).head<2>().norm() < 0.04; }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    HandTarget& h = t.hand[0];
    const Vec3 b = obj_pos(s);
    Vec3 dir = goal_ - b;
    dir.z() = 0;
    const double remaining = dir.norm();
    dir /= std::max(remaining, 1e-6);
    const double contact = half() * 1.25 + (planar() ? 0.02 : 0.008);
    const double push_z = planar() ? e_.workspace_lo.z() : 0.02;
    h.grip = 1;
    // The closed fingers form a flat pusher along the hand's y axis: face the push
    // direction (modulo pi), chosen before contact and kept while pushing.
    if (sc_.phase < 2) {
      double yaw = std::atan2(dir.y(), dir.x());
      if (yaw > M_PI / 2) yaw -= M_PI;
      if (yaw <= -M_PI / 2) yaw += M_PI;
      push_yaw_ = ctx_.yaw_control ? yaw : 0.0;
      push_dir_ = dir;
    }
    h.yaw = push_yaw_;
    // The pushing pose behind the block, on the line to the goal.
    Vec3 behind = b - dir * (contact + 0.03);
    behind.z() = push_z;
    // Where the hand is relative to the block, along the push direction of the approach
    // (near the goal the block-to-goal direction becomes noisy, so it is not used there).
    const Vec3 rel = s.ee_pos[0] - b;
    const Vec3& pd = push_dir_;
    const double along = rel.head<2>().dot(pd.head<2>());
    const double lateral = std::fabs(rel.x() * pd.y() - rel.y() * pd.x());
    ++sc_.steps;
    t.phase = sc_.phase;
    switch (sc_.phase) {
      case 0:  // above the approach point (hands) / straight to it (pusher)
        h.pos = planar() ? behind : Vec3(behind.x(), behind.y(), 0.1);
        if (reached(s, 0, h.pos, 0.012)) sc_.next();
        break;
      case 1:
        h.pos = behind;
        if (reached(s, 0, h.pos, 0.008)) sc_.next();
        break;
      case 2: {  // push through the block towards the goal
        // Aim at the pose behind the block on its current line to the goal, a little
        // ahead: the hand re-centres on the line while it pushes (slowly near the goal).
        h.pos = b + dir * std::min(0.012, remaining) - dir * contact;
        h.speed = 0.6;  // slower pushes veer less
        if (remaining > 0.04 && ctx_.yaw_control) {
          double yaw = std::atan2(dir.y(), dir.x());
          if (yaw > M_PI / 2) yaw -= M_PI;
          if (yaw <= -M_PI / 2) yaw += M_PI;
          push_yaw_ = yaw;
        }
        h.pos.z() = push_z;
        if (remaining > 0.04) push_dir_ = dir;
        if (remaining < 0.012 || (goal_ - b).head<2>().dot(pd.head<2>()) < 0.008) sc_.next();  // there, or passing it
        else if (along > -contact * 0.5 || lateral > 0.03) sc_.reset();  // lost the block: approach again
        break;
      }
      default:  // back off, then up
        t.phase = 3;
        if (sc_.steps == 1) retreat_ = s.ee_pos[0] - push_dir_ * 0.04;
        h.pos = retreat_;
        if (!planar()) h.pos.z() = sc_.steps > 2 ? 0.08 : push_z;
        t.finished = true;
        break;
    }
    return t;
  }
  double time_limit_s() const override { return 14; }
  std::vector<double> object_state(const TaskState& s) const override {
    std::vector<double> v;
    push3(&v, obj_pos(s));
    push4(&v, xquat(s.d, obj_));
    push3(&v, goal_);
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    return fill_all({"push the {obj} to the {goal}", "slide the {obj} onto the {goal}",
                     "move the {obj} to the {goal} by pushing it", "shove the {obj} towards the {goal}"});
  }

 private:
  int obj_ = 0, obj_joint_ = 0, goal_body_ = 0;
  int color_ = 0;
  Vec3 goal_, retreat_ = Vec3::Zero(), push_dir_ = Vec3::UnitX();
  double push_yaw_ = 0;
  Script sc_;
};

// ---- lift / pick-place / stack / can / insertion share one object + pick script ------------

enum class PickKind { kLift, kPickPlace, kStack, kCan, kInsertion };

class PickTask : public BaseTask {
 public:
  PickTask(const TaskContext& c, PickKind kind) : BaseTask(c), kind_(kind) {}
  TaskFamily family() const override {
    switch (kind_) {
      case PickKind::kLift: return TaskFamily::kLift;
      case PickKind::kPickPlace: return TaskFamily::kPickPlace;
      case PickKind::kStack: return TaskFamily::kStack;
      case PickKind::kCan: return TaskFamily::kPickPlaceCan;
      case PickKind::kInsertion: return TaskFamily::kInsertion;
    }
    return TaskFamily::kLift;
  }
  double half() const {  // half height of the picked object
    switch (kind_) {
      case PickKind::kCan: return 0.04;
      case PickKind::kInsertion: return 0.045;
      case PickKind::kStack: return std::min(0.018, block_half());
      default: return block_half();
    }
  }
  double half_xy() const {
    switch (kind_) {
      case PickKind::kCan: return std::min(0.022, 0.62 * e_.finger_open_half);
      case PickKind::kInsertion: return std::min(0.018, 0.55 * e_.finger_open_half);
      default: return half();
    }
  }
  static constexpr double kBaseHalf = 0.026;  // stack: the bottom block
  static constexpr double kHoleHalf = 0.032;  // insertion: inner half width of the socket
  static constexpr double kBinHalf = 0.075;   // can: inner half width of the bin
  std::string objects_xml() const override {
    std::string s;
    const std::string col = rgb(kColors[0]);
    switch (kind_) {
      case PickKind::kCan:
        s += "<body name=\"obj\" pos=\"0 0 0.04\"><freejoint name=\"obj\"/><geom type=\"cylinder\" size=\"" +
             f5(half_xy()) + " " + f5(half()) +
             "\" rgba=\"0.8 0.1 0.1 1\" mass=\"0.08\" friction=\"1.2 0.01 0.001\" condim=\"4\"/></body>\n";
        s += "<body name=\"goal\" pos=\"0 0 0\">";
        for (int i = 0; i < 4; ++i) {
          const double a = i < 2 ? (i == 0 ? 1 : -1) : 0, b = i >= 2 ? (i == 2 ? 1 : -1) : 0;
          const double sx = a != 0 ? 0.006 : kBinHalf + 0.012, sy = b != 0 ? 0.006 : kBinHalf + 0.012;
          s += "<geom type=\"box\" pos=\"" + f5(a * (kBinHalf + 0.006)) + " " + f5(b * (kBinHalf + 0.006)) +
               " 0.015\" size=\"" + f5(sx) + " " + f5(sy) + " 0.015\" rgba=\"0.35 0.3 0.25 1\"/>";
        }
        s += "<geom type=\"box\" pos=\"0 0 0.002\" size=\"" + f5(kBinHalf) + " " + f5(kBinHalf) +
             " 0.002\" rgba=\"0.45 0.4 0.3 1\"/></body>\n";
        break;
      case PickKind::kInsertion:
        s += "<body name=\"obj\" pos=\"0 0 0.045\"><freejoint name=\"obj\"/><geom type=\"box\" size=\"" +
             f5(half_xy()) + " " + f5(half_xy()) + " " + f5(half()) +
             "\" rgba=\"0.2 0.4 0.85 1\" mass=\"0.08\" friction=\"1.2 0.01 0.001\" condim=\"4\"/></body>\n";
        s += "<body name=\"goal\" pos=\"0 0 0\">";
        for (int i = 0; i < 4; ++i) {
          const double a = i < 2 ? (i == 0 ? 1 : -1) : 0, b = i >= 2 ? (i == 2 ? 1 : -1) : 0;
          const double sx = a != 0 ? 0.01 : kHoleHalf + 0.02, sy = b != 0 ? 0.01 : kHoleHalf + 0.02;
          s += "<geom type=\"box\" pos=\"" + f5(a * (kHoleHalf + 0.01)) + " " + f5(b * (kHoleHalf + 0.01)) +
               " 0.03\" size=\"" + f5(sx) + " " + f5(sy) + " 0.03\" rgba=\"0.55 0.55 0.6 1\"/>";
        }
        s += "</body>\n";
        break;
      case PickKind::kStack:
        s += block_xml("obj", half(), rgb(kColors[0]), 0.04);
        s += block_xml("base", kBaseHalf, rgb(kColors[2]), 0.4);
        break;
      case PickKind::kPickPlace:
        s += block_xml("obj", half(), rgb(kColors[0]));
        s += block_xml("distractor", half(), rgb(kColors[3]));
        s += marker_xml("goal", "0.95 0.95 0.95 1", 0.04);
        break;
      case PickKind::kLift:
        s += block_xml("obj", half(), rgb(kColors[0]));
        break;
    }
    return s;
  }
  Status bind(const mjModel* m) override {
    ROLD_ASSIGN_OR_RETURN(obj_, id_of(m, mjOBJ_BODY, "obj"));
    ROLD_ASSIGN_OR_RETURN(obj_joint_, id_of(m, mjOBJ_JOINT, "obj"));
    obj_geom_ = m->body_geomadr[obj_];
    if (kind_ == PickKind::kStack) {
      ROLD_ASSIGN_OR_RETURN(base_, id_of(m, mjOBJ_BODY, "base"));
      ROLD_ASSIGN_OR_RETURN(base_joint_, id_of(m, mjOBJ_JOINT, "base"));
      base_geom_ = m->body_geomadr[base_];
    }
    if (kind_ == PickKind::kPickPlace) {
      ROLD_ASSIGN_OR_RETURN(distractor_, id_of(m, mjOBJ_BODY, "distractor"));
      ROLD_ASSIGN_OR_RETURN(distractor_joint_, id_of(m, mjOBJ_JOINT, "distractor"));
      distractor_geom_ = m->body_geomadr[distractor_];
    }
    if (kind_ == PickKind::kPickPlace || kind_ == PickKind::kCan || kind_ == PickKind::kInsertion) {
      ROLD_ASSIGN_OR_RETURN(goal_body_, id_of(m, mjOBJ_BODY, "goal"));
    }
    return {};
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData* d, Rng& rng) override {
    const Region r = table_region(e_, 0.05);
    const double spread = (kind_ == PickKind::kCan || kind_ == PickKind::kInsertion) ? 0.16 : 0.1;
    const auto pts = sample_apart(rng, r, 3, spread, 0.0);
    const double yaw = kind_ == PickKind::kCan ? 0.0 : rng.uniform(-max_yaw(), max_yaw());
    set_free(m, d, obj_joint_, Vec3(pts[0].x(), pts[0].y(), half()), yaw);
    color_ = rng.uniform_int(kNumColors);
    set_color(m, obj_geom_, color_);
    goal_ = Vec3(pts[1].x(), pts[1].y(), 0.0);
    pick_.reset();
    switch (kind_) {
      case PickKind::kLift:
        pick_instruction(rng, std::string(kColors[color_].name) + " block");
        break;
      case PickKind::kPickPlace: {
        int other = (color_ + 1 + rng.uniform_int(kNumColors - 1)) % kNumColors;
        set_color(m, distractor_geom_, other);
        set_free(m, d, distractor_joint_, Vec3(pts[2].x(), pts[2].y(), half()), rng.uniform(-0.7, 0.7));
        set_body(m, goal_body_, Vec3(goal_.x(), goal_.y(), 0.001));
        pick_instruction(rng, std::string(kColors[color_].name) + " block", "white circle");
        break;
      }
      case PickKind::kStack: {
        int other = (color_ + 1 + rng.uniform_int(kNumColors - 1)) % kNumColors;
        set_color(m, base_geom_, other);
        set_free(m, d, base_joint_, Vec3(goal_.x(), goal_.y(), kBaseHalf), rng.uniform(-0.3, 0.3));
        pick_instruction(rng, std::string(kColors[color_].name) + " block",
                         std::string(kColors[other].name) + " block");
        break;
      }
      case PickKind::kCan:
        set_body(m, goal_body_, goal_);
        pick_instruction(rng, "can", "bin");
        break;
      case PickKind::kInsertion:
        set_body(m, goal_body_, goal_);
        pick_instruction(rng, "peg", "square hole");
        break;
    }
    return hand_start(e_, rng);
  }
  void set_color(mjModel* m, int geom, int c) {
    m->geom_rgba[4 * geom] = kColors[c].r; m->geom_rgba[4 * geom + 1] = kColors[c].g;
    m->geom_rgba[4 * geom + 2] = kColors[c].b;
  }
  Vec3 obj_pos(const TaskState& s) const { return xpos(s.d, obj_); }
  bool success(const TaskState& s) const override {
    const Vec3 o = obj_pos(s);
    switch (kind_) {
      case PickKind::kLift: return o.z() > half() + 0.06;
      case PickKind::kPickPlace:
        return (o - goal_).head<2>().norm() < 0.035 && o.z() < half() + 0.012 && s.grip[0] < 0.5;
      case PickKind::kStack: {
        const Vec3 b = xpos(s.d, base_);
        return (o - b).head<2>().norm() < 0.022 && o.z() > b.z() + kBaseHalf + 0.6 * half() && s.grip[0] < 0.5;
      }
      case PickKind::kCan:
        return std::fabs(o.x() - goal_.x()) < kBinHalf - 0.01 && std::fabs(o.y() - goal_.y()) < kBinHalf - 0.01 &&
               o.z() < 0.07 && s.grip[0] < 0.5;
      case PickKind::kInsertion:
        return (o - goal_).head<2>().norm() < 0.02 && o.z() < 0.07 && s.grip[0] < 0.5;
    }
    return false;
  }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    const Vec3 o = obj_pos(s);
    const double yaw = ctx_.yaw_control && kind_ != PickKind::kCan ? box_grasp_yaw(yaw_of(xquat(s.d, obj_))) : 0.0;
    double grasp_z = std::max(kind_ == PickKind::kInsertion ? o.z() + 0.022 : o.z(), 0.016);
    // Tall objects: grasp high enough that the palm clears the top (short fingers).
    grasp_z = std::max(grasp_z, o.z() + half() + 0.006 - (e_.finger_length - 0.012));
    Vec3 place = goal_;
    double carry_z = 0.14;
    switch (kind_) {
      case PickKind::kLift: carry_z = half() + 0.11; break;
      case PickKind::kPickPlace: place.z() = half() + 0.006; break;
      case PickKind::kStack: {
        const Vec3 b = xpos(s.d, base_);
        place = Vec3(b.x(), b.y(), b.z() + kBaseHalf + half() + 0.006);
        break;
      }
      case PickKind::kCan: place.z() = half() + 0.012; carry_z = 0.16; break;
      case PickKind::kInsertion: place.z() = half() + 0.004 + 0.022; carry_z = 0.2; break;
    }
    if (kind_ == PickKind::kInsertion) carry_z = std::min(carry_z, e_.workspace_hi.z() - 0.01);
    bool done = false;
    t.hand[0] = pick_.step(s, 0, o, yaw, grasp_z, kind_ != PickKind::kLift, place, carry_z, &done);
    t.finished = done;
    return t;
  }
  double time_limit_s() const override { return kind_ == PickKind::kLift ? 10 : 16; }
  std::vector<double> object_state(const TaskState& s) const override {
    std::vector<double> v;
    push3(&v, obj_pos(s));
    push4(&v, xquat(s.d, obj_));
    if (kind_ == PickKind::kStack) push3(&v, xpos(s.d, base_));
    else if (kind_ != PickKind::kLift) push3(&v, goal_);
    push3(&v, obj_pos(s) - s.ee_pos[0]);
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    switch (kind_) {
      case PickKind::kLift:
        return fill_all({"lift the {obj}", "pick up the {obj}", "raise the {obj} off the table",
                         "grab the {obj} and lift it up"});
      case PickKind::kPickPlace:
        return fill_all({"put the {obj} on the {goal}", "pick up the {obj} and place it on the {goal}",
                         "move the {obj} onto the {goal}", "place the {obj} in the {goal}"});
      case PickKind::kStack:
        return fill_all({"stack the {obj} on the {goal}", "put the {obj} on top of the {goal}",
                         "place the {obj} onto the {goal}", "build a tower: {obj} on {goal}"});
      case PickKind::kCan:
        return fill_all({"put the {obj} in the {goal}", "pick up the {obj} and drop it into the {goal}",
                         "place the soda {obj} inside the {goal}", "move the {obj} into the {goal}"});
      case PickKind::kInsertion:
        return fill_all({"insert the {obj} into the {goal}", "put the {obj} in the {goal}",
                         "fit the {obj} into the {goal}", "place the {obj} inside the {goal}"});
    }
    return {};
  }

 private:
  PickKind kind_;
  int obj_ = 0, obj_joint_ = 0, obj_geom_ = 0;
  int base_ = 0, base_joint_ = 0, base_geom_ = 0;
  int distractor_ = 0, distractor_joint_ = 0, distractor_geom_ = 0;
  int goal_body_ = 0;
  int color_ = 0;
  Vec3 goal_ = Vec3::Zero();
  Script sc_;
  PickScript pick_;
};

// ---- press button -----------------------------------------------------------------------

class ButtonTask : public BaseTask {
 public:
  using BaseTask::BaseTask;
  TaskFamily family() const override { return TaskFamily::kPressButton; }
  static constexpr double kCapTop = 0.05, kTravel = 0.02;
  std::string objects_xml() const override {
    // The cap does not collide with its base (collision bits); the joint range stops it.
    return "<body name=\"button\" pos=\"0 0 0\">"
           "<geom type=\"box\" pos=\"0 0 0.015\" size=\"0.04 0.04 0.015\" rgba=\"0.3 0.3 0.3 1\" contype=\"2\" "
           "conaffinity=\"3\"/>"
           "<body name=\"cap\" pos=\"0 0 0.04\"><joint name=\"cap\" type=\"slide\" axis=\"0 0 1\" range=\"-0.02 0\" "
           "stiffness=\"60\" damping=\"2\" springref=\"0\"/>"
           "<geom type=\"cylinder\" size=\"0.024 0.01\" rgba=\"0.85 0.1 0.1 1\" mass=\"0.02\" contype=\"4\" "
           "conaffinity=\"1\"/></body></body>\n";
  }
  Status bind(const mjModel* m) override {
    ROLD_ASSIGN_OR_RETURN(button_, id_of(m, mjOBJ_BODY, "button"));
    ROLD_ASSIGN_OR_RETURN(cap_joint_, id_of(m, mjOBJ_JOINT, "cap"));
    ROLD_ASSIGN_OR_RETURN(cap_, id_of(m, mjOBJ_BODY, "cap"));
    cap_geom_ = m->body_geomadr[cap_];
    return {};
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData*, Rng& rng) override {
    const Region r = table_region(e_, 0.06);
    pos_ = r.sample(rng, 0.0);
    set_body(m, button_, pos_);
    pressed_ = false;
    const int c = rng.uniform_int(kNumColors);
    m->geom_rgba[4 * cap_geom_] = kColors[c].r; m->geom_rgba[4 * cap_geom_ + 1] = kColors[c].g;
    m->geom_rgba[4 * cap_geom_ + 2] = kColors[c].b;
    sc_.reset();
    pick_instruction(rng, std::string(kColors[c].name) + " button");
    return hand_start(e_, rng);
  }
  double depth(const TaskState& s) const { return -jq(s.m, s.d, cap_joint_); }
  // The button latches (like a switch with a lamp): once pressed, the task is done.
  void after_step(const TaskState& s) override { pressed_ = pressed_ || depth(s) > 0.012; }
  bool success(const TaskState& s) const override { return pressed_ || depth(s) > 0.012; }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    HandTarget& h = t.hand[0];
    h.grip = 1;
    const double tip = 0.012;  // the ee site sits this far above the fingertips
    const Vec3 above(pos_.x(), pos_.y(), kCapTop + tip + 0.06);
    const Vec3 press(pos_.x(), pos_.y(), kCapTop + tip - 0.018);
    ++sc_.steps;
    switch (sc_.phase) {
      case 0: h.pos = above; if (reached(s, 0, above, 0.01) && sc_.steps >= hold_steps(s, 0.2)) sc_.next(); break;
      case 1: h.pos = press; if (success(s) && sc_.steps >= 2) sc_.next(); break;
      default: h.pos = above; t.finished = true; break;
    }
    return t;
  }
  double time_limit_s() const override { return 8; }
  std::vector<double> object_state(const TaskState& s) const override {
    std::vector<double> v;
    push3(&v, pos_ + Vec3(0, 0, kCapTop));
    v.push_back(depth(s));
    v.push_back(pressed_ ? 1.0 : 0.0);
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    return fill_all({"press the {obj}", "push the {obj} down", "push down on the {obj}", "hit the {obj}"});
  }

 private:
  int button_ = 0, cap_ = 0, cap_joint_ = 0, cap_geom_ = 0;
  bool pressed_ = false;
  Vec3 pos_ = Vec3::Zero();
  Script sc_;
};

// ---- drawer and door: a fixture with a bar handle the closed fingers hook behind ----------

// Collision bits: the fixture's shell (2) touches the robot (1) but not the moving part (4).
constexpr const char* kShell = "contype=\"2\" conaffinity=\"3\" rgba=\"0.6 0.55 0.5 1\"";
constexpr const char* kMoving = "contype=\"4\" conaffinity=\"1\"";

class DrawerTask : public BaseTask {
 public:
  using BaseTask::BaseTask;
  TaskFamily family() const override { return TaskFamily::kOpenDrawer; }
  static constexpr double kFront = -0.1, kGap = 0.05, kHandleZ = 0.07;
  std::string objects_xml() const override {
    std::ostringstream s;
    s << "<body name=\"cabinet\" pos=\"0.15 0 0\">"
      << "<geom type=\"box\" pos=\"0.1 0 0.07\" size=\"0.01 0.12 0.07\" " << kShell << "/>"
      << "<geom type=\"box\" pos=\"0 0.13 0.07\" size=\"0.11 0.01 0.07\" " << kShell << "/>"
      << "<geom type=\"box\" pos=\"0 -0.13 0.07\" size=\"0.11 0.01 0.07\" " << kShell << "/>"
      << "<geom type=\"box\" pos=\"0 0 0.15\" size=\"0.11 0.14 0.01\" " << kShell << "/>"
      << "<body name=\"drawer\" pos=\"0 0 0\"><joint name=\"drawer\" type=\"slide\" axis=\"-1 0 0\" range=\"0 0.16\" "
         "damping=\"3\"/>"
      << "<geom type=\"box\" pos=\"" << kFront << " 0 0.065\" size=\"0.01 0.115 0.06\" rgba=\"0.75 0.7 0.6 1\" "
      << kMoving << " mass=\"0.3\"/>"
      << "<geom type=\"box\" pos=\"0 0 0.012\" size=\"0.1 0.11 0.006\" rgba=\"0.7 0.65 0.55 1\" " << kMoving << "/>"
      << "<geom type=\"capsule\" fromto=\"" << kFront - 0.01 - kGap - 0.008 << " -0.05 " << kHandleZ << " "
      << kFront - 0.01 - kGap - 0.008 << " 0.05 " << kHandleZ << "\" size=\"0.008\" rgba=\"0.2 0.2 0.2 1\" " << kMoving
      << "/>";
    for (double y : {-0.05, 0.05})
      s << "<geom type=\"box\" pos=\"" << kFront - 0.01 - (kGap + 0.008) / 2 << " " << y << " " << kHandleZ
        << "\" size=\"" << (kGap + 0.008) / 2 << " 0.006 0.006\" rgba=\"0.2 0.2 0.2 1\" " << kMoving << "/>";
    s << "</body></body>\n";
    return s.str();
  }
  Status bind(const mjModel* m) override {
    ROLD_ASSIGN_OR_RETURN(cabinet_, id_of(m, mjOBJ_BODY, "cabinet"));
    ROLD_ASSIGN_OR_RETURN(joint_, id_of(m, mjOBJ_JOINT, "drawer"));
    return {};
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData*, Rng& rng) override {
    pos_ = Vec3(rng.uniform(0.12, std::min(0.2, e_.workspace_hi.x() + 0.02)), rng.uniform(-0.1, 0.1), 0);
    set_body(m, cabinet_, pos_);
    sc_.reset();
    pick_instruction(rng, "drawer");
    return hand_start(e_, rng);
  }
  double opening(const TaskState& s) const { return jq(s.m, s.d, joint_); }
  bool success(const TaskState& s) const override { return opening(s) > 0.1; }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    HandTarget& h = t.hand[0];
    h.grip = 1;
    const double q = opening(s);
    const Vec3 gap(pos_.x() + kFront - 0.01 - kGap / 2 - q, pos_.y(), kHandleZ + 0.004);
    const Vec3 above = gap + Vec3(0, 0, 0.1);
    ++sc_.steps;
    switch (sc_.phase) {
      case 0: h.pos = above; if (reached(s, 0, above, 0.008)) sc_.next(); break;
      case 1: h.pos = gap; if (reached(s, 0, gap, 0.007)) sc_.next(); break;
      case 2:
        h.pos = Vec3(pos_.x() + kFront - 0.01 - kGap / 2 - 0.15, pos_.y(), gap.z());
        if (q > 0.13) sc_.next();
        break;
      default: h.pos = gap + Vec3(-0.01, 0, 0.1); t.finished = true; break;
    }
    return t;
  }
  double time_limit_s() const override { return 10; }
  std::vector<double> object_state(const TaskState& s) const override {
    std::vector<double> v;
    push3(&v, Vec3(pos_.x() + kFront - 0.07 - opening(s), pos_.y(), kHandleZ));
    v.push_back(opening(s));
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    return fill_all({"open the {obj}", "pull the {obj} open", "pull out the {obj}", "slide the {obj} open"});
  }

 private:
  int cabinet_ = 0, joint_ = 0;
  Vec3 pos_ = Vec3::Zero();
  Script sc_;
};

class DoorTask : public BaseTask {
 public:
  using BaseTask::BaseTask;
  TaskFamily family() const override { return TaskFamily::kOpenDoor; }
  // Door frame at the hinge; the plate spans +y, the handle bar lies in front (-x) of it.
  static constexpr double kWidth = 0.22, kGap = 0.05, kHandleY = 0.16, kHandleZ = 0.09;
  std::string objects_xml() const override {
    std::ostringstream s;
    s << "<body name=\"frame\" pos=\"0.15 -0.11 0\">"
      << "<geom type=\"box\" pos=\"0.12 " << kWidth / 2 << " 0.1\" size=\"0.01 " << kWidth / 2 + 0.02 << " 0.1\" "
      << kShell << "/>"
      << "<geom type=\"box\" pos=\"0.06 -0.015 0.1\" size=\"0.065 0.01 0.1\" " << kShell << "/>"
      << "<geom type=\"box\" pos=\"0.06 " << kWidth + 0.015 << " 0.1\" size=\"0.065 0.01 0.1\" " << kShell << "/>"
      << "<body name=\"door\" pos=\"0 0 0\"><joint name=\"door\" type=\"hinge\" axis=\"0 0 1\" range=\"0 1.5\" "
         "damping=\"0.3\"/>"
      << "<geom type=\"box\" pos=\"0 " << kWidth / 2 << " 0.1\" size=\"0.006 " << kWidth / 2 - 0.004
      << " 0.095\" rgba=\"0.55 0.35 0.2 1\" " << kMoving << " mass=\"0.3\"/>"
      << "<geom type=\"capsule\" fromto=\"" << -0.006 - kGap - 0.008 << " " << kHandleY - 0.035 << " " << kHandleZ
      << " " << -0.006 - kGap - 0.008 << " " << kHandleY + 0.035 << " " << kHandleZ
      << "\" size=\"0.008\" rgba=\"0.85 0.75 0.2 1\" " << kMoving << "/>";
    for (double y : {kHandleY - 0.035, kHandleY + 0.035})
      s << "<geom type=\"box\" pos=\"" << -0.006 - (kGap + 0.008) / 2 << " " << y << " " << kHandleZ << "\" size=\""
        << (kGap + 0.008) / 2 << " 0.005 0.005\" rgba=\"0.85 0.75 0.2 1\" " << kMoving << "/>";
    s << "</body></body>\n";
    return s.str();
  }
  Status bind(const mjModel* m) override {
    ROLD_ASSIGN_OR_RETURN(frame_, id_of(m, mjOBJ_BODY, "frame"));
    ROLD_ASSIGN_OR_RETURN(joint_, id_of(m, mjOBJ_JOINT, "door"));
    return {};
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData*, Rng& rng) override {
    hinge_ = Vec3(rng.uniform(0.1, std::min(0.18, e_.workspace_hi.x())), rng.uniform(-0.16, -0.08), 0);
    set_body(m, frame_, hinge_);
    sc_.reset();
    pick_instruction(rng, "door");
    return hand_start(e_, rng);
  }
  double angle(const TaskState& s) const { return jq(s.m, s.d, joint_); }
  bool success(const TaskState& s) const override { return angle(s) > 0.7; }
  Vec3 gap_at(double theta) const {
    const Vec3 local(-0.006 - kGap / 2, kHandleY, kHandleZ + 0.004);
    return hinge_ + Eigen::AngleAxisd(theta, Vec3::UnitZ()) * local;
  }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    HandTarget& h = t.hand[0];
    h.grip = 1;
    const double th = angle(s);
    ++sc_.steps;
    switch (sc_.phase) {
      case 0: h.pos = gap_at(th) + Vec3(0, 0, 0.1); if (reached(s, 0, h.pos, 0.008)) sc_.next(); break;
      case 1: h.pos = gap_at(th); if (reached(s, 0, h.pos, 0.007)) sc_.next(); break;
      case 2: {
        const double ahead = std::min(th + 0.3, 1.1);
        h.pos = gap_at(ahead);
        h.yaw = ctx_.yaw_control ? std::min(th + 0.15, 1.0) : 0.0;
        if (th > 0.9) sc_.next();
        break;
      }
      default:
        h.pos = gap_at(th) + Vec3(-0.02, 0, 0.1);
        h.yaw = ctx_.yaw_control ? th : 0.0;
        t.finished = true;
        break;
    }
    return t;
  }
  double time_limit_s() const override { return 14; }
  std::vector<double> object_state(const TaskState& s) const override {
    std::vector<double> v;
    push3(&v, gap_at(angle(s)));
    v.push_back(angle(s));
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    return fill_all({"open the {obj}", "pull the cabinet {obj} open", "swing the {obj} open",
                     "open the cupboard {obj}"});
  }

 private:
  int frame_ = 0, joint_ = 0;
  Vec3 hinge_ = Vec3::Zero();
  Script sc_;
};

// ---- navigation (wheeled base) --------------------------------------------------------

class NavigateTask : public BaseTask {
 public:
  using BaseTask::BaseTask;
  TaskFamily family() const override { return TaskFamily::kNavigate; }
  std::string objects_xml() const override {
    std::string s;
    for (int i = 0; i < 3; ++i)
      s += "<body name=\"goal" + std::to_string(i) + "\" pos=\"0 0 0.002\"><geom type=\"cylinder\" size=\"0.12 0.002\" rgba=\"" +
           rgb(kColors[i]) + "\" contype=\"0\" conaffinity=\"0\"/><geom type=\"box\" pos=\"0 0 0.25\" size=\"0.03 0.03 0.25\" rgba=\"" +
           rgb(kColors[i]) + "\" contype=\"0\" conaffinity=\"0\"/></body>\n";
    return s;
  }
  Status bind(const mjModel* m) override {
    for (int i = 0; i < 3; ++i) {
      ROLD_ASSIGN_OR_RETURN(goal_body_[i], id_of(m, mjOBJ_BODY, "goal" + std::to_string(i)));
    }
    return {};
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData*, Rng& rng) override {
    const Region r{-1.2, 1.2, -1.2, 1.2};
    const auto pts = sample_apart(rng, r, 4, 0.5, 0.0);
    for (int i = 0; i < 3; ++i) {
      goal_[i] = pts[i + 1];
      set_body(m, goal_body_[i], Vec3(goal_[i].x(), goal_[i].y(), 0.002));
    }
    which_ = rng.uniform_int(3);
    pick_instruction(rng, kColors[which_].name);
    return {Vec3(pts[0].x(), pts[0].y(), 0.08), Vec3::Zero()};
  }
  double dist(const TaskState& s) const { return (s.ee_pos[0] - goal_[which_]).head<2>().norm(); }
  bool success(const TaskState& s) const override { return dist(s) < 0.15; }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    t.hand[0].pos = Vec3(goal_[which_].x(), goal_[which_].y(), 0.08);
    t.finished = dist(s) < 0.05;
    return t;
  }
  double time_limit_s() const override { return 20; }
  std::vector<double> object_state(const TaskState&) const override {
    return {goal_[which_].x(), goal_[which_].y()};
  }
  std::vector<std::string> paraphrases() const override {
    return fill_all({"drive to the {obj} marker", "go to the {obj} pole", "navigate to the {obj} spot",
                     "move the robot next to the {obj} post"});
  }

 private:
  int goal_body_[3] = {};
  Vec3 goal_[3];
  int which_ = 0;
};

// ---- bi-manual lift ----------------------------------------------------------------------

class BimanualLiftTask : public BaseTask {
 public:
  using BaseTask::BaseTask;
  TaskFamily family() const override { return TaskFamily::kBimanualLift; }
  std::string objects_xml() const override {
    return block_xml("obj0", block_half(), rgb(kColors[0])) + block_xml("obj1", block_half(), rgb(kColors[2]));
  }
  Status bind(const mjModel* m) override {
    for (int k = 0; k < 2; ++k) {
      ROLD_ASSIGN_OR_RETURN(obj_[k], id_of(m, mjOBJ_BODY, "obj" + std::to_string(k)));
      ROLD_ASSIGN_OR_RETURN(joint_[k], id_of(m, mjOBJ_JOINT, "obj" + std::to_string(k)));
    }
    return {};
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData* d, Rng& rng) override {
    for (int k = 0; k < 2; ++k) {
      const double ys = k == 0 ? -1 : 1;
      set_free(m, d, joint_[k], Vec3(rng.uniform(-0.12, 0.12), ys * rng.uniform(0.1, 0.25), block_half()),
               rng.uniform(-0.6, 0.6));
      pick_[k].reset();
    }
    pick_instruction(rng, "both blocks");
    std::array<Vec3, 2> start;
    for (int k = 0; k < 2; ++k)
      start[k] = Vec3(rng.uniform(-0.1, 0.0), (k == 0 ? -1 : 1) * rng.uniform(0.15, 0.25), rng.uniform(0.16, 0.22));
    return start;
  }
  bool success(const TaskState& s) const override {
    return xpos(s.d, obj_[0]).z() > block_half() + 0.05 && xpos(s.d, obj_[1]).z() > block_half() + 0.05;
  }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    bool done[2] = {false, false};
    for (int k = 0; k < 2; ++k) {
      const Vec3 o = xpos(s.d, obj_[k]);
      t.hand[k] = pick_[k].step(s, k, o, box_grasp_yaw(yaw_of(xquat(s.d, obj_[k]))), std::max(o.z(), 0.016), false,
                                o, block_half() + 0.1, &done[k]);
    }
    t.finished = done[0] && done[1];
    return t;
  }
  double time_limit_s() const override { return 10; }
  std::vector<double> object_state(const TaskState& s) const override {
    std::vector<double> v;
    push3(&v, xpos(s.d, obj_[0]));
    push3(&v, xpos(s.d, obj_[1]));
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    return fill_all({"lift {obj} with both arms", "pick up {obj} at once", "raise {obj}, one in each hand",
                     "use both grippers to lift the blocks"});
  }

 private:
  int obj_[2] = {}, joint_[2] = {};
  PickScript pick_[2];
};

}  // namespace

Result<std::unique_ptr<Task>> make_task(TaskFamily family, const TaskContext& ctx) {
  if (ctx.robot == nullptr) return invalid_argument("make_task: no robot");
  if (!task_supported(family, ctx.robot->control))
    return invalid_argument(std::string("task '") + task_family_name(family) + "' is not supported by " +
                            ctx.robot->name);
  switch (family) {
    case TaskFamily::kReach: return std::unique_ptr<Task>(new ReachTask(ctx));
    case TaskFamily::kPush: return std::unique_ptr<Task>(new PushTask(ctx));
    case TaskFamily::kPickPlace: return std::unique_ptr<Task>(new PickTask(ctx, PickKind::kPickPlace));
    case TaskFamily::kLift: return std::unique_ptr<Task>(new PickTask(ctx, PickKind::kLift));
    case TaskFamily::kStack: return std::unique_ptr<Task>(new PickTask(ctx, PickKind::kStack));
    case TaskFamily::kPickPlaceCan: return std::unique_ptr<Task>(new PickTask(ctx, PickKind::kCan));
    case TaskFamily::kInsertion: return std::unique_ptr<Task>(new PickTask(ctx, PickKind::kInsertion));
    case TaskFamily::kPressButton: return std::unique_ptr<Task>(new ButtonTask(ctx));
    case TaskFamily::kOpenDrawer: return std::unique_ptr<Task>(new DrawerTask(ctx));
    case TaskFamily::kOpenDoor: return std::unique_ptr<Task>(new DoorTask(ctx));
    case TaskFamily::kNavigate: return std::unique_ptr<Task>(new NavigateTask(ctx));
    case TaskFamily::kBimanualLift: return std::unique_ptr<Task>(new BimanualLiftTask(ctx));
  }
  return internal_error("make_task: unhandled family");
}

}  // namespace rold::sim
