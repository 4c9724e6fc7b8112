// The tasks that grasp a tool or a part by a handle and use it on a fixture: put a square nut
// on a square peg (robomimic NutAssemblySquare), a round ring on a round peg (Meta-World
// assembly), and hammer a nail in (Meta-World hammer). Their experts hold the part by its
// handle and steer the part itself, from its measured pose, to the fixture: whatever the part
// turned by in the fingers, the hand's target is where the part ends up where it must be.
#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include "task_common.h"

namespace rold::sim::detail {
namespace {

// The hand pose (xy, yaw) that puts a held part at xy `want` with yaw `want_yaw`, keeping the
// part's measured pose relative to the hand (ee at `ee`, yaw `ee_yaw`; part at `part`, yaw
// `part_yaw`).
Vec3 hand_for_part(const Vec3& ee, double ee_yaw, const Vec3& part, double part_yaw, const Vec3& want, double want_yaw,
                   double* hand_yaw) {
  const Vec3 off = Eigen::AngleAxisd(-ee_yaw, Vec3::UnitZ()) * Vec3(part.x() - ee.x(), part.y() - ee.y(), 0);
  *hand_yaw = ee_yaw + wrap_angle(want_yaw - part_yaw);
  const Vec3 p = Vec3(want.x(), want.y(), 0) - Eigen::AngleAxisd(*hand_yaw, Vec3::UnitZ()) * off;
  return Vec3(p.x(), p.y(), ee.z());
}

// The yaw a hand grasps a bar of yaw psi with (fingers across the bar), in (-pi/2, pi/2].
double bar_grasp_yaw(double psi) {
  double a = wrap_angle(psi);
  if (a > M_PI / 2) a -= M_PI;
  if (a <= -M_PI / 2) a += M_PI;
  return a;
}

// Phases 0-2 of taking a bar-like handle at `at` from above (the nut's, the hammer's): over
// it with the fingers across the bar (yaw psi), down to grasp_z, close and hold. Sets h and
// returns true while the script is in those phases; *grasp_yaw and *lift_from (where the
// hand closed) are kept by the task for its next phases.
bool grasp_bar(const TaskState& s, Script& sc, bool yaw_control, double psi, const Vec3& at, double grasp_z,
               double* grasp_yaw, Vec3* lift_from, HandTarget& h) {
  switch (sc.phase) {
    case 0:
      *grasp_yaw = yaw_control ? bar_grasp_yaw(psi) : 0.0;
      h.pos = Vec3(at.x(), at.y(), grasp_z + 0.08);
      h.yaw = *grasp_yaw;
      if (reached(s, 0, h.pos, 0.012) && yaw_reached(s, 0, h.yaw, 0.08)) sc.next();
      return true;
    case 1:
      h.pos = Vec3(at.x(), at.y(), grasp_z);
      h.yaw = *grasp_yaw;
      if (reached(s, 0, h.pos, 0.007)) sc.next();
      if (sc.steps > 8 * s.hz) sc.reset();
      return true;
    case 2:
      h.pos = Vec3(at.x(), at.y(), grasp_z);
      h.yaw = *grasp_yaw;
      h.grip = 1;
      if (sc.steps >= hold_steps(s, 0.4)) {
        *lift_from = s.ee_pos[0];
        sc.next();
      }
      return true;
    default:
      return false;
  }
}

// ---- square nut on a square peg / round ring on a round peg -----------------------------

// The nut: a ring of capsules (square: 4 along the sides; round: 12 along a 12-gon) with a
// flat handle along its local +x; the body's origin is the ring's centre, kHalfZ above the
// table when it rests. Capsules, not boxes: MuJoCo 2.2's box-box test gave thin boxes on the
// table bogus deep contacts that shot the nut away (9 of 100 episodes); the handle's box
// rides 4 mm above the table for the same reason.
class NutTask : public BaseTask {
 public:
  NutTask(const TaskContext& c, bool square) : BaseTask(c), square_(square) {}
  TaskFamily family() const override { return square_ ? TaskFamily::kNutAssemblySquare : TaskFamily::kAssembly; }
  static constexpr double kHalfZ = 0.01;       // the nut's half height (the capsules' radius)
  static constexpr double kSquareHole = 0.02;  // square: inner half width of the nut
  static constexpr double kSquarePeg = 0.015;  // square: half width of the peg (5 mm clearance)
  static constexpr double kSquarePegTop = 0.08;
  static constexpr double kRingRadius = 0.035;  // round: the capsules' centre line (inner radius 2.4 cm)
  static constexpr double kRoundPeg = 0.016;    // round: the peg's radius (8 mm clearance)
  static constexpr double kRoundPegTop = 0.1;
  // The ring's outer half width, and the handle's centre (where the fingers hold it).
  double outer() const { return square_ ? kSquareHole + 2 * kHalfZ : kRingRadius + kHalfZ; }
  double grasp_x() const { return outer() + 0.028; }
  std::string objects_xml() const override {
    std::ostringstream s;
    const std::string ring = square_ ? "0.75 0.6 0.2 1" : "0.2 0.55 0.75 1";
    s << "<body name=\"nut\" pos=\"0 0 " << f5(kHalfZ) << "\"><freejoint name=\"nut\"/>";
    const std::string common = "\" size=\"" + f5(kHalfZ) +
                               "\" mass=\"0.012\" friction=\"1.2 0.01 0.001\" condim=\"4\" rgba=\"" + ring + "\"/>";
    auto capsule = [&](double x0, double y0, double x1, double y1) {
      s << "<geom type=\"capsule\" fromto=\"" << f5(x0) << " " << f5(y0) << " 0 " << f5(x1) << " " << f5(y1) << " 0"
        << common;
    };
    if (square_) {
      const double c = kSquareHole + kHalfZ;
      for (double sg : {-1.0, 1.0}) {
        capsule(-c, sg * c, c, sg * c);
        capsule(sg * c, -c, sg * c, c);
      }
    } else {
      for (int i = 0; i < 12; ++i) {
        const double a = (i - 0.5) * M_PI / 6, b = (i + 0.5) * M_PI / 6;
        capsule(kRingRadius * std::cos(a), kRingRadius * std::sin(a), kRingRadius * std::cos(b),
                kRingRadius * std::sin(b));
      }
    }
    s << "<geom type=\"box\" pos=\"" << f5(grasp_x()) << " 0 0.002\" size=\"0.03 0.01 " << f5(kHalfZ - 0.002)
      << "\" mass=\"0.02\" friction=\"1.2 0.01 0.001\" condim=\"4\" rgba=\"0.3 0.3 0.32 1\"/></body>\n";
    s << "<body name=\"peg\" pos=\"0 0 0\">";
    if (square_)
      s << "<geom type=\"box\" pos=\"0 0 " << f5(kSquarePegTop / 2) << "\" size=\"" << f5(kSquarePeg) << " "
        << f5(kSquarePeg) << " " << f5(kSquarePegTop / 2) << "\" rgba=\"0.55 0.4 0.3 1\"/>";
    else
      s << "<geom type=\"capsule\" fromto=\"0 0 0 0 0 " << f5(kRoundPegTop - kRoundPeg) << "\" size=\"" << f5(kRoundPeg)
        << "\" rgba=\"0.8 0.25 0.2 1\"/>";
    s << "</body>\n";
    return s.str();
  }
  Status bind(const mjModel* m) override {
    ROLD_ASSIGN_OR_RETURN(nut_, id_of(m, mjOBJ_BODY, "nut"));
    ROLD_ASSIGN_OR_RETURN(nut_joint_, id_of(m, mjOBJ_JOINT, "nut"));
    ROLD_ASSIGN_OR_RETURN(peg_, id_of(m, mjOBJ_BODY, "peg"));
    return {};
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData* d, Rng& rng) override {
    // The nut and the peg anywhere on the table, 20 cm apart or more.
    const Region r = table_region(e_, 0.06);
    const auto pts = sample_apart(rng, r, 2, 0.2, 0.0);
    set_free(m, d, nut_joint_, Vec3(pts[0].x(), pts[0].y(), kHalfZ), rng.uniform(-max_yaw(), max_yaw()));
    peg_pos_ = Vec3(pts[1].x(), pts[1].y(), 0.0);
    set_body(m, peg_, peg_pos_);
    sc_.reset();
    if (square_)
      pick_instruction(rng, "square nut", "peg");
    else
      pick_instruction(rng, "ring", "peg");
    return hand_start(e_, rng);
  }
  Vec3 nut_pos(const TaskState& s) const { return xpos(s.d, nut_); }
  double nut_yaw(const TaskState& s) const { return yaw_of(xquat(s.d, nut_)); }
  // robomimic's on_peg: the nut's centre over the peg's footprint and low on it.
  bool success(const TaskState& s) const override {
    const Vec3 n = nut_pos(s);
    if (n.z() > 0.03) return false;
    if (square_) return std::fabs(n.x() - peg_pos_.x()) < kSquarePeg && std::fabs(n.y() - peg_pos_.y()) < kSquarePeg;
    return (n - peg_pos_).head<2>().norm() < kRoundPeg;
  }
  // The yaw the nut must have to slide down the peg: square, the nearest multiple of pi/2.
  double aligned_yaw(double yaw) const {
    if (!square_) return yaw;
    return std::round(yaw / (M_PI / 2)) * (M_PI / 2);
  }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    HandTarget& h = t.hand[0];
    const Vec3 n = nut_pos(s);
    const double yaw = nut_yaw(s);
    const Vec3 handle = n + Eigen::AngleAxisd(yaw, Vec3::UnitZ()) * Vec3(grasp_x(), 0, 0);
    const double grasp_z = std::max(n.z() + 0.002, 0.016);
    const double carry_z = (square_ ? kSquarePegTop : kRoundPegTop) + 0.06;
    const double want_yaw = aligned_yaw(yaw);
    ++sc_.steps;
    t.phase = sc_.phase;
    if (grasp_bar(s, sc_, ctx_.yaw_control, yaw, handle, grasp_z, &grasp_yaw_, &lift_from_, h)) return t;
    switch (sc_.phase) {
      case 3:  // straight up, above the peg's top
        h.pos = Vec3(lift_from_.x(), lift_from_.y(), carry_z);
        h.yaw = grasp_yaw_;
        h.grip = 1;
        if (reached(s, 0, h.pos, 0.02)) sc_.next();
        break;
      case 4:                                  // the nut over the peg, turned to fit it
      case 5: {                                // and down around it
        if (n.z() < s.ee_pos[0].z() - 0.05) {  // dropped: start again
          sc_.reset();
          break;
        }
        double hand_yaw = 0;
        h.pos = hand_for_part(s.ee_pos[0], s.ee_yaw[0], n, yaw, peg_pos_, want_yaw, &hand_yaw);
        h.yaw = ctx_.yaw_control ? hand_yaw : s.ee_yaw[0];
        h.grip = 1;
        const bool over = (n - peg_pos_).head<2>().norm() < 0.004 && std::fabs(wrap_angle(want_yaw - yaw)) < 0.04;
        if (sc_.phase == 4) {
          h.pos.z() = carry_z;
          if (over && sc_.steps >= 2) sc_.next();
        } else {
          h.pos.z() = s.ee_pos[0].z() + (kHalfZ - n.z()) - 0.004;
          h.speed = 0.4;
          if (n.z() < kHalfZ + 0.006) sc_.next();
          if (sc_.steps > 5 * s.hz) {  // stuck on the peg's top: lift and align again
            sc_.phase = 3;
            sc_.steps = 0;
            lift_from_ = s.ee_pos[0];
          }
        }
        break;
      }
      case 6:
        h.pos = s.ee_pos[0];
        h.yaw = s.ee_yaw[0];
        if (sc_.steps >= hold_steps(s, 0.3)) {
          lift_from_ = s.ee_pos[0];
          sc_.next();
        }
        break;
      default:
        h.pos = lift_from_ + Vec3(0, 0, 0.08);
        h.yaw = s.ee_yaw[0];
        t.finished = reached(s, 0, h.pos, 0.02);
        break;
    }
    return t;
  }
  double time_limit_s() const override { return 20; }
  std::vector<double> object_state(const TaskState& s) const override {
    std::vector<double> v;
    push3(&v, nut_pos(s));
    push4(&v, xquat(s.d, nut_));
    push3(&v, peg_pos_);
    push3(&v, nut_pos(s) - s.ee_pos[0]);
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    if (square_)
      return fill_all({"put the {obj} on the {goal}", "fit the {obj} onto the square {goal}",
                       "pick up the {obj} by its handle and put it on the {goal}", "slide the {obj} down the {goal}",
                       "place the {obj} around the {goal}"});
    return fill_all({"put the {obj} on the {goal}", "slide the {obj} onto the round {goal}",
                     "pick up the {obj} by its handle and put it over the {goal}", "assemble the {obj} on the {goal}",
                     "place the {obj} around the {goal}"});
  }

 private:
  bool square_;
  int nut_ = 0, nut_joint_ = 0, peg_ = 0;
  Vec3 peg_pos_ = Vec3::Zero();
  Vec3 lift_from_ = Vec3::Zero();
  double grasp_yaw_ = 0;
  Script sc_;
};

// ---- hammer a nail in -------------------------------------------------------------------

// Collision bits, as the fixtures have them: the board (2) touches the robot and the hammer
// (1) but not the nail (4), which slides in it.
constexpr const char* kBoard = "contype=\"2\" conaffinity=\"3\" rgba=\"0.6 0.5 0.4 1\"";
constexpr const char* kNail = "contype=\"4\" conaffinity=\"1\" rgba=\"0.7 0.7 0.75 1\"";

// The hammer: a handle along its local x and a heavier head at the +x end whose front face
// strikes; the body's origin is the handle's centre, kHalfZ above the table when it rests.
// The nail sticks out of a board towards the robot (-x) and slides into it (+x) against
// friction; it stays where it is pushed.
class HammerTask : public BaseTask {
 public:
  using BaseTask::BaseTask;
  TaskFamily family() const override { return TaskFamily::kHammer; }
  static constexpr double kHalfZ = 0.012;   // the handle's half height
  static constexpr double kGraspX = 0.045;  // where the fingers hold the handle (near the centre of mass)
  static constexpr double kFaceX = 0.102;   // the head's front face
  static constexpr double kFaceZ = 0.006;   // the head's centre above the handle's axis
  static constexpr double kOut = 0.054;     // how far the nail's head sticks out of the board
  static constexpr double kDepth = 0.03;    // success: the nail driven in this far
  std::string objects_xml() const override {
    std::ostringstream s;
    s << "<body name=\"hammer\" pos=\"0 0 " << f5(kHalfZ) << "\"><freejoint name=\"hammer\"/>"
      << "<geom type=\"box\" size=\"0.07 0.01 " << f5(kHalfZ)
      << "\" mass=\"0.03\" friction=\"1.2 0.01 0.001\" condim=\"4\" rgba=\"0.55 0.35 0.2 1\"/>"
      << "<geom type=\"box\" pos=\"" << f5(kFaceX - 0.016) << " 0 " << f5(kFaceZ) << "\" size=\"0.016 0.035 "
      << f5(kHalfZ + kFaceZ) << "\" mass=\"0.08\" friction=\"1.2 0.01 0.001\" condim=\"4\" rgba=\"0.3 0.3 0.33 1\"/>"
      << "</body>\n";
    s << "<body name=\"board\" pos=\"0 0 0\"><geom type=\"box\" pos=\"0.03 0 0.06\" size=\"0.03 0.07 0.06\" " << kBoard
      << "/>"
      << "<body name=\"nail\" pos=\"0 0 0.06\"><joint name=\"nail\" type=\"slide\" axis=\"1 0 0\" range=\"0 0.05\" "
         "damping=\"4\" frictionloss=\"3\"/>"
      << "<geom type=\"cylinder\" fromto=\"" << f5(-kOut + 0.004) << " 0 0 -0.006 0 0\" size=\"0.005\" mass=\"0.02\" "
      << kNail << "/>"
      << "<geom type=\"cylinder\" fromto=\"" << f5(-kOut) << " 0 0 " << f5(-kOut + 0.004)
      << " 0 0\" size=\"0.014\" mass=\"0.01\" " << kNail << "/></body></body>\n";
    return s.str();
  }
  Status bind(const mjModel* m) override {
    ROLD_ASSIGN_OR_RETURN(hammer_, id_of(m, mjOBJ_BODY, "hammer"));
    ROLD_ASSIGN_OR_RETURN(hammer_joint_, id_of(m, mjOBJ_JOINT, "hammer"));
    ROLD_ASSIGN_OR_RETURN(board_, id_of(m, mjOBJ_BODY, "board"));
    ROLD_ASSIGN_OR_RETURN(nail_body_, id_of(m, mjOBJ_BODY, "nail"));
    ROLD_ASSIGN_OR_RETURN(nail_, id_of(m, mjOBJ_JOINT, "nail"));
    return {};
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData* d, Rng& rng) override {
    // The board beyond the hammer (+x), the nail at a random height.
    board_pos_ = Vec3(rng.uniform(0.1, std::min(0.16, e_.workspace_hi.x() - 0.02)), rng.uniform(-0.12, 0.12), 0);
    set_body(m, board_, board_pos_);
    nail_z_ = rng.uniform(0.045, 0.08);
    set_body(m, nail_body_, Vec3(0, 0, nail_z_));
    const double yaw = rng.uniform(-std::min(0.4, max_yaw()), std::min(0.4, max_yaw()));
    set_free(m, d, hammer_joint_, Vec3(rng.uniform(-0.17, -0.08), rng.uniform(-0.2, 0.2), kHalfZ), yaw);
    sc_.reset();
    pick_instruction(rng, "nail", "hammer");
    return hand_start(e_, rng);
  }
  double depth(const TaskState& s) const { return jq(s.m, s.d, nail_); }
  bool success(const TaskState& s) const override { return depth(s) >= kDepth; }
  // Where the nail's head is now (its centre, on the face the hammer hits).
  Vec3 nail_tip(const TaskState& s) const { return Vec3(board_pos_.x() - kOut + depth(s), board_pos_.y(), nail_z_); }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    HandTarget& h = t.hand[0];
    const Vec3 o = xpos(s.d, hammer_);
    const Quat q = xquat(s.d, hammer_);
    const double yaw = yaw_of(q);
    const Vec3 grasp = o + q * Vec3(kGraspX, 0, 0);
    const Vec3 face = o + q * Vec3(kFaceX, 0, kFaceZ);
    const double grasp_z = std::max(grasp.z() + 0.002, 0.016);
    const Vec3 tip = nail_tip(s);
    const double carry_z = 0.14;
    // The hand's target that brings the head's face to `want`, the hammer along +x.
    auto face_to = [&](const Vec3& want) {
      double hand_yaw = 0;
      Vec3 p = hand_for_part(s.ee_pos[0], s.ee_yaw[0], face, yaw, want, 0.0, &hand_yaw);
      p.z() = s.ee_pos[0].z() + (want.z() - face.z());
      h.pos = p;
      h.yaw = ctx_.yaw_control ? hand_yaw : s.ee_yaw[0];
      h.grip = 1;
    };
    ++sc_.steps;
    t.phase = sc_.phase;
    if (sc_.phase >= 4 && sc_.phase <= 6 && o.z() < s.ee_pos[0].z() - 0.05) sc_.reset();  // dropped it
    if (grasp_bar(s, sc_, ctx_.yaw_control, yaw, grasp, grasp_z, &grasp_yaw_, &lift_from_, h)) return t;
    switch (sc_.phase) {
      case 3:
        h.pos = Vec3(lift_from_.x(), lift_from_.y(), carry_z);
        h.yaw = grasp_yaw_;
        h.grip = 1;
        if (reached(s, 0, h.pos, 0.02)) sc_.next();
        break;
      case 4: {  // in front of the nail, high, the hammer turned to point at it
        face_to(Vec3(tip.x() - 0.05, tip.y(), carry_z));
        if ((face - Vec3(tip.x() - 0.05, tip.y(), face.z())).norm() < 0.01 && std::fabs(wrap_angle(yaw)) < 0.05)
          sc_.next();
        break;
      }
      case 5: {  // down to the nail's height
        const Vec3 pre(tip.x() - 0.05, tip.y(), tip.z());
        face_to(pre);
        if ((face - pre).norm() < 0.006 && std::fabs(wrap_angle(yaw)) < 0.05) sc_.next();
        break;
      }
      case 6:  // strike through: the face to where the nail's head is driven in fully
        face_to(Vec3(board_pos_.x() - kOut + 0.06, tip.y(), tip.z()));
        if (depth(s) >= kDepth + 0.008 || sc_.steps > 4 * s.hz) sc_.next();
        break;
      default:  // back off
        face_to(Vec3(tip.x() - 0.05, tip.y(), tip.z()));
        t.finished = face.x() < tip.x() - 0.04;
        break;
    }
    return t;
  }
  double time_limit_s() const override { return 16; }
  std::vector<double> object_state(const TaskState& s) const override {
    std::vector<double> v;
    push3(&v, xpos(s.d, hammer_));
    push4(&v, xquat(s.d, hammer_));
    push3(&v, nail_tip(s));
    v.push_back(depth(s));
    push3(&v, xpos(s.d, hammer_) - s.ee_pos[0]);
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    return fill_all({"hammer the {obj} in", "pick up the {goal} and drive the {obj} in",
                     "use the {goal} to hit the {obj}", "knock the {obj} into the board with the {goal}",
                     "hammer in the {obj}"});
  }

 private:
  int hammer_ = 0, hammer_joint_ = 0, board_ = 0, nail_body_ = 0, nail_ = 0;
  Vec3 board_pos_ = Vec3::Zero();
  double nail_z_ = 0.06;
  Vec3 lift_from_ = Vec3::Zero();
  double grasp_yaw_ = 0;
  Script sc_;
};

}  // namespace

std::unique_ptr<Task> make_assembly_task(TaskFamily f, const TaskContext& c) {
  switch (f) {
    case TaskFamily::kNutAssemblySquare:
      return std::make_unique<NutTask>(c, true);
    case TaskFamily::kAssembly:
      return std::make_unique<NutTask>(c, false);
    case TaskFamily::kHammer:
      return std::make_unique<HammerTask>(c);
    default:
      return nullptr;
  }
}

}  // namespace rold::sim::detail
