// The tasks that grasp an object with PickScript: lift, pick-place, stack, can, insertion, and
// the bi-manual lift (one script per hand).
#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "task_common.h"

namespace rold::sim::detail {
namespace {

// Lift, pick-place, stack, can and insertion share one object and PickScript.
enum class PickKind { kLift, kPickPlace, kStack, kCan, kInsertion };

// ---- lift / pick-place / stack / can / insertion share one object + pick script ------------

class PickTask : public BaseTask {
 public:
  PickTask(const TaskContext& c, PickKind kind) : BaseTask(c), kind_(kind) {}
  TaskFamily family() const override {
    switch (kind_) {
      case PickKind::kLift:
        return TaskFamily::kLift;
      case PickKind::kPickPlace:
        return TaskFamily::kPickPlace;
      case PickKind::kStack:
        return TaskFamily::kStack;
      case PickKind::kCan:
        return TaskFamily::kPickPlaceCan;
      case PickKind::kInsertion:
        return TaskFamily::kInsertion;
    }
    return TaskFamily::kLift;
  }
  double half() const {  // half height of the picked object
    switch (kind_) {
      case PickKind::kCan:
        return 0.04;
      case PickKind::kInsertion:
        return 0.045;
      case PickKind::kStack:
        return std::min(0.018, block_half());
      default:
        return block_half();
    }
  }
  double half_xy() const {
    switch (kind_) {
      case PickKind::kCan:
        return std::min(0.022, 0.62 * e_.finger_open_half);
      case PickKind::kInsertion:
        return std::min(0.018, 0.55 * e_.finger_open_half);
      default:
        return half();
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
    m->geom_rgba[4 * geom] = kColors[c].r;
    m->geom_rgba[4 * geom + 1] = kColors[c].g;
    m->geom_rgba[4 * geom + 2] = kColors[c].b;
  }
  Vec3 obj_pos(const TaskState& s) const { return xpos(s.d, obj_); }
  bool success(const TaskState& s) const override {
    const Vec3 o = obj_pos(s);
    switch (kind_) {
      case PickKind::kLift:
        return o.z() > half() + 0.06;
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
      case PickKind::kLift:
        carry_z = half() + 0.11;
        break;
      case PickKind::kPickPlace:
        place.z() = half() + 0.006;
        break;
      case PickKind::kStack: {
        const Vec3 b = xpos(s.d, base_);
        place = Vec3(b.x(), b.y(), b.z() + kBaseHalf + half() + 0.006);
        break;
      }
      case PickKind::kCan:
        place.z() = half() + 0.012;
        carry_z = 0.16;
        break;
      case PickKind::kInsertion:
        place.z() = half() + 0.004 + 0.022;
        carry_z = 0.2;
        break;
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
    if (kind_ == PickKind::kStack)
      push3(&v, xpos(s.d, base_));
    else if (kind_ != PickKind::kLift)
      push3(&v, goal_);
    push3(&v, obj_pos(s) - s.ee_pos[0]);
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    switch (kind_) {
      case PickKind::kLift:
        return fill_all(
            {"lift the {obj}", "pick up the {obj}", "raise the {obj} off the table", "grab the {obj} and lift it up"});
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
      t.hand[k] = pick_[k].step(s, k, o, box_grasp_yaw(yaw_of(xquat(s.d, obj_[k]))), std::max(o.z(), 0.016), false, o,
                                block_half() + 0.1, &done[k]);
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

std::unique_ptr<Task> make_pick_task(TaskFamily f, const TaskContext& c) {
  switch (f) {
    case TaskFamily::kLift:
      return std::make_unique<PickTask>(c, PickKind::kLift);
    case TaskFamily::kPickPlace:
      return std::make_unique<PickTask>(c, PickKind::kPickPlace);
    case TaskFamily::kStack:
      return std::make_unique<PickTask>(c, PickKind::kStack);
    case TaskFamily::kPickPlaceCan:
      return std::make_unique<PickTask>(c, PickKind::kCan);
    case TaskFamily::kInsertion:
      return std::make_unique<PickTask>(c, PickKind::kInsertion);
    case TaskFamily::kBimanualLift:
      return std::make_unique<BimanualLiftTask>(c);
    default:
      return nullptr;
  }
}

}  // namespace rold::sim::detail
