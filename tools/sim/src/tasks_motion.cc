// The tasks that move the hand or the base to a place: reach, push, navigate.
#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "task_common.h"

namespace rold::sim::detail {
namespace {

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
        s += "<body name=\"target" + std::to_string(i) +
             "\" pos=\"0 0 0.1\"><geom type=\"sphere\" size=\"0.02\" rgba=\"" + rgb(kColors[i], 1) +
             "\" contype=\"0\" conaffinity=\"0\"/></body>\n";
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
        if (remaining < 0.012 || (goal_ - b).head<2>().dot(pd.head<2>()) < 0.008)
          sc_.next();  // there, or passing it
        else if (along > -contact * 0.5 || lateral > 0.03)
          sc_.reset();  // lost the block: approach again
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

// ---- navigation (wheeled base) --------------------------------------------------------

class NavigateTask : public BaseTask {
 public:
  using BaseTask::BaseTask;
  TaskFamily family() const override { return TaskFamily::kNavigate; }
  std::string objects_xml() const override {
    std::string s;
    for (int i = 0; i < 3; ++i)
      s += "<body name=\"goal" + std::to_string(i) +
           "\" pos=\"0 0 0.002\"><geom type=\"cylinder\" size=\"0.12 0.002\" rgba=\"" + rgb(kColors[i]) +
           "\" contype=\"0\" conaffinity=\"0\"/><geom type=\"box\" pos=\"0 0 0.25\" size=\"0.03 0.03 0.25\" rgba=\"" +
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
  std::vector<double> object_state(const TaskState&) const override { return {goal_[which_].x(), goal_[which_].y()}; }
  std::vector<std::string> paraphrases() const override {
    return fill_all({"drive to the {obj} marker", "go to the {obj} pole", "navigate to the {obj} spot",
                     "move the robot next to the {obj} post"});
  }

 private:
  int goal_body_[3] = {};
  Vec3 goal_[3];
  int which_ = 0;
};

}  // namespace

std::unique_ptr<Task> make_motion_task(TaskFamily f, const TaskContext& c) {
  switch (f) {
    case TaskFamily::kReach:
      return std::make_unique<ReachTask>(c);
    case TaskFamily::kPush:
      return std::make_unique<PushTask>(c);
    case TaskFamily::kNavigate:
      return std::make_unique<NavigateTask>(c);
    default:
      return nullptr;
  }
}

}  // namespace rold::sim::detail
