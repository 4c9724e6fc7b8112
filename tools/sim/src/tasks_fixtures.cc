// The tasks that work a fixture: press a button, open a drawer, open a door.
#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include "task_common.h"

namespace rold::sim::detail {
namespace {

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
    m->geom_rgba[4 * cap_geom_] = kColors[c].r;
    m->geom_rgba[4 * cap_geom_ + 1] = kColors[c].g;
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
      case 0:
        h.pos = above;
        if (reached(s, 0, above, 0.01) && sc_.steps >= hold_steps(s, 0.2)) sc_.next();
        break;
      case 1:
        h.pos = press;
        if (success(s) && sc_.steps >= 2) sc_.next();
        break;
      default:
        h.pos = above;
        t.finished = true;
        break;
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
      case 0:
        h.pos = above;
        if (reached(s, 0, above, 0.008)) sc_.next();
        break;
      case 1:
        h.pos = gap;
        if (reached(s, 0, gap, 0.007)) sc_.next();
        break;
      case 2:
        h.pos = Vec3(pos_.x() + kFront - 0.01 - kGap / 2 - 0.15, pos_.y(), gap.z());
        if (q > 0.13) sc_.next();
        break;
      default:
        h.pos = gap + Vec3(-0.01, 0, 0.1);
        t.finished = true;
        break;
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
      case 0:
        h.pos = gap_at(th) + Vec3(0, 0, 0.1);
        if (reached(s, 0, h.pos, 0.008)) sc_.next();
        break;
      case 1:
        h.pos = gap_at(th);
        if (reached(s, 0, h.pos, 0.007)) sc_.next();
        break;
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
    return fill_all(
        {"open the {obj}", "pull the cabinet {obj} open", "swing the {obj} open", "open the cupboard {obj}"});
  }

 private:
  int frame_ = 0, joint_ = 0;
  Vec3 hinge_ = Vec3::Zero();
  Script sc_;
};

}  // namespace

std::unique_ptr<Task> make_fixture_task(TaskFamily f, const TaskContext& c) {
  switch (f) {
    case TaskFamily::kPressButton:
      return std::make_unique<ButtonTask>(c);
    case TaskFamily::kOpenDrawer:
      return std::make_unique<DrawerTask>(c);
    case TaskFamily::kOpenDoor:
      return std::make_unique<DoorTask>(c);
    default:
      return nullptr;
  }
}

}  // namespace rold::sim::detail
