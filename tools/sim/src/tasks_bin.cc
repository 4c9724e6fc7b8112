// Bin picking (Meta-World bin-picking): a block lies in one open bin and goes into the other,
// with PickScript; the fingers reach into the bin between its walls.
#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include "task_common.h"

namespace rold::sim::detail {
namespace {

class BinPickingTask : public BaseTask {
 public:
  using BaseTask::BaseTask;
  TaskFamily family() const override { return TaskFamily::kBinPicking; }
  static constexpr double kInner = 0.08;   // inner half width of a bin
  static constexpr double kWall = 0.04;    // wall height
  static constexpr double kFloor = 0.004;  // floor thickness
  static constexpr double kSpread = 0.02;  // the block's offset from its bin's centre, at most
  static std::string bin_xml(const std::string& name, const char* rgba) {
    std::ostringstream s;
    s << "<body name=\"" << name << "\" pos=\"0 0 0\">";
    s << "<geom type=\"box\" pos=\"0 0 " << f5(kFloor / 2) << "\" size=\"" << f5(kInner + 0.01) << " "
      << f5(kInner + 0.01) << " " << f5(kFloor / 2) << "\" rgba=\"" << rgba << "\"/>";
    for (double sg : {-1.0, 1.0}) {
      s << "<geom type=\"box\" pos=\"" << f5(sg * (kInner + 0.005)) << " 0 " << f5(kWall / 2) << "\" size=\"0.005 "
        << f5(kInner + 0.01) << " " << f5(kWall / 2) << "\" rgba=\"" << rgba << "\"/>";
      s << "<geom type=\"box\" pos=\"0 " << f5(sg * (kInner + 0.005)) << " " << f5(kWall / 2) << "\" size=\""
        << f5(kInner) << " 0.005 " << f5(kWall / 2) << "\" rgba=\"" << rgba << "\"/>";
    }
    s << "</body>\n";
    return s.str();
  }
  std::string objects_xml() const override {
    return block_xml("obj", block_half(), rgb(kColors[0])) + bin_xml("bin_from", "0.5 0.5 0.52 1") +
           bin_xml("bin_to", rgb(kColors[2]).c_str());
  }
  Status bind(const mjModel* m) override {
    ROLD_ASSIGN_OR_RETURN(obj_, id_of(m, mjOBJ_BODY, "obj"));
    ROLD_ASSIGN_OR_RETURN(obj_joint_, id_of(m, mjOBJ_JOINT, "obj"));
    ROLD_ASSIGN_OR_RETURN(from_, id_of(m, mjOBJ_BODY, "bin_from"));
    ROLD_ASSIGN_OR_RETURN(to_, id_of(m, mjOBJ_BODY, "bin_to"));
    return {};
  }
  void set_rgb(mjModel* m, int geom, const Color& c) {
    m->geom_rgba[4 * geom] = c.r;
    m->geom_rgba[4 * geom + 1] = c.g;
    m->geom_rgba[4 * geom + 2] = c.b;
  }
  std::array<Vec3, 2> randomize(mjModel* m, mjData* d, Rng& rng) override {
    // The bins side by side across the table (which one holds the block is random).
    const double side = rng.bernoulli(0.5) ? 1.0 : -1.0;
    const double x_hi = std::min(0.1, e_.workspace_hi.x() - kInner - 0.03);
    from_pos_ = Vec3(rng.uniform(-0.1, x_hi), side * rng.uniform(0.11, 0.15), 0);
    to_pos_ = Vec3(rng.uniform(-0.1, x_hi), -side * rng.uniform(0.11, 0.15), 0);
    set_body(m, from_, from_pos_);
    set_body(m, to_, to_pos_);
    const Vec3 o(from_pos_.x() + rng.uniform(-kSpread, kSpread), from_pos_.y() + rng.uniform(-kSpread, kSpread),
                 kFloor + block_half());
    set_free(m, d, obj_joint_, o, rng.uniform(-max_yaw(), max_yaw()));
    const int c = rng.uniform_int(kNumColors);
    const int bin_c = (c + 1 + rng.uniform_int(kNumColors - 1)) % kNumColors;
    set_rgb(m, m->body_geomadr[obj_], kColors[c]);
    for (int g = 0; g < m->body_geomnum[to_]; ++g) set_rgb(m, m->body_geomadr[to_] + g, kColors[bin_c]);
    pick_.reset();
    pick_instruction(rng, std::string(kColors[c].name) + " block", std::string(kColors[bin_c].name) + " bin");
    return hand_start(e_, rng);
  }
  Vec3 obj_pos(const TaskState& s) const { return xpos(s.d, obj_); }
  bool success(const TaskState& s) const override {
    const Vec3 o = obj_pos(s);
    const double in = kInner - 0.6 * block_half();
    return std::fabs(o.x() - to_pos_.x()) < in && std::fabs(o.y() - to_pos_.y()) < in && o.z() < kWall &&
           s.grip[0] < 0.5;
  }
  ExpertTarget expert(const TaskState& s) override {
    ExpertTarget t;
    const Vec3 o = obj_pos(s);
    const double yaw = ctx_.yaw_control ? box_grasp_yaw(yaw_of(xquat(s.d, obj_))) : 0.0;
    const Vec3 place(to_pos_.x(), to_pos_.y(), kFloor + block_half() + 0.006);
    bool done = false;
    t.hand[0] = pick_.step(s, 0, o, yaw, std::max(o.z(), 0.016), true, place, 0.15, &done);
    t.finished = done;
    t.phase = pick_.sc.phase;
    return t;
  }
  double time_limit_s() const override { return 16; }
  std::vector<double> object_state(const TaskState& s) const override {
    std::vector<double> v;
    push3(&v, obj_pos(s));
    push4(&v, xquat(s.d, obj_));
    push3(&v, to_pos_);
    push3(&v, obj_pos(s) - s.ee_pos[0]);
    return v;
  }
  std::vector<std::string> paraphrases() const override {
    return fill_all({"move the {obj} into the other bin", "put the {obj} in the {goal}",
                     "pick the {obj} out of its bin and drop it in the {goal}", "transfer the {obj} to the {goal}",
                     "place the {obj} inside the {goal}"});
  }

 private:
  int obj_ = 0, obj_joint_ = 0, from_ = 0, to_ = 0;
  Vec3 from_pos_ = Vec3::Zero(), to_pos_ = Vec3::Zero();
  PickScript pick_;
};

}  // namespace

std::unique_ptr<Task> make_bin_task(TaskFamily f, const TaskContext& c) {
  if (f == TaskFamily::kBinPicking) return std::make_unique<BinPickingTask>(c);
  return nullptr;
}

}  // namespace rold::sim::detail
