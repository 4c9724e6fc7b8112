// The helpers the task classes share (task_common.h).
#include "task_common.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace rold::sim::detail {

std::string f5(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.5g", v);
  return b;
}

std::string rgb(const Color& c, float a) {
  return f5(c.r) + " " + f5(c.g) + " " + f5(c.b) + " " + f5(a);
}

std::string fill(std::string t, const std::string& obj, const std::string& goal) {
  auto rep = [&](const std::string& key, const std::string& val) {
    for (size_t p; (p = t.find(key)) != std::string::npos;) t.replace(p, key.size(), val);
  };
  rep("{obj}", obj);
  rep("{goal}", goal);
  return t;
}

std::string block_xml(const std::string& name, double half, const std::string& rgba, double mass) {
  return "<body name=\"" + name + "\" pos=\"0 0 " + f5(half) + "\"><freejoint name=\"" + name +
         "\"/><geom type=\"box\" size=\"" + f5(half) + " " + f5(half) + " " + f5(half) + "\" rgba=\"" + rgba +
         "\" mass=\"" + f5(mass) + "\" friction=\"1.2 0.01 0.001\" condim=\"4\"/></body>\n";
}

std::string marker_xml(const std::string& name, const std::string& rgba, double radius) {
  return "<body name=\"" + name + "\" pos=\"0 0 0.001\"><geom type=\"cylinder\" size=\"" + f5(radius) +
         " 0.001\" rgba=\"" + rgba + "\" contype=\"0\" conaffinity=\"0\"/></body>\n";
}

Vec3 xpos(const mjData* d, int body) {
  return Vec3(d->xpos[3 * body], d->xpos[3 * body + 1], d->xpos[3 * body + 2]);
}

Quat xquat(const mjData* d, int body) {
  return Quat(d->xquat[4 * body], d->xquat[4 * body + 1], d->xquat[4 * body + 2], d->xquat[4 * body + 3]);
}

double yaw_of(const Quat& q) {
  return quat_to_euler(q).z();
}

double box_grasp_yaw(double psi) {
  double a = std::fmod(psi, M_PI / 2);
  if (a > M_PI / 4) a -= M_PI / 2;
  if (a <= -M_PI / 4) a += M_PI / 2;
  return a;
}

double jq(const mjModel* m, const mjData* d, int joint) {
  return d->qpos[m->jnt_qposadr[joint]];
}

// A box spawned with its face exactly on the table's gave MuJoCo 2.2's box-box test a bogus
// contact 0.5-0.9 m deep now and then, which shot the block off the table during the settling
// steps (3 of 50 stack episodes failed that way).
void set_free(const mjModel* m, mjData* d, int joint, const Vec3& p, double yaw) {
  const int a = m->jnt_qposadr[joint];
  const Quat q(Eigen::AngleAxisd(yaw, Vec3::UnitZ()));
  d->qpos[a] = p.x();
  d->qpos[a + 1] = p.y();
  d->qpos[a + 2] = p.z() + 0.001;
  d->qpos[a + 3] = q.w();
  d->qpos[a + 4] = q.x();
  d->qpos[a + 5] = q.y();
  d->qpos[a + 6] = q.z();
}

void set_body(mjModel* m, int body, const Vec3& p) {
  m->body_pos[3 * body] = p.x();
  m->body_pos[3 * body + 1] = p.y();
  m->body_pos[3 * body + 2] = p.z();
}

Result<int> id_of(const mjModel* m, int type, const std::string& name) {
  const int id = mj_name2id(m, type, name.c_str());
  if (id < 0) return internal_error("scene has no '" + name + "'");
  return id;
}

void push3(std::vector<double>* v, const Vec3& p) {
  v->insert(v->end(), {p.x(), p.y(), p.z()});
}

void push4(std::vector<double>* v, const Quat& q) {
  v->insert(v->end(), {q.w(), q.x(), q.y(), q.z()});
}

bool reached(const TaskState& s, int hand, const Vec3& target, double tol) {
  return (s.ee_pos[hand] - target).norm() < tol;
}

bool yaw_reached(const TaskState& s, int hand, double yaw, double tol) {
  return std::fabs(wrap_angle(s.ee_yaw[hand] - yaw)) < tol;
}

int hold_steps(const TaskState& s, double seconds) {
  return std::max(2, static_cast<int>(std::ceil(seconds * s.hz)));
}

Region table_region(const EmbodimentSpec& e, double margin) {
  return {std::max(e.workspace_lo.x(), -0.2) + margin, std::min(e.workspace_hi.x(), 0.2) - margin,
          std::max(e.workspace_lo.y(), -0.24) + margin, std::min(e.workspace_hi.y(), 0.24) - margin};
}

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

std::array<Vec3, 2> hand_start(const EmbodimentSpec& e, Rng& rng) {
  Vec3 p(rng.uniform(-0.12, 0.0), rng.uniform(-0.08, 0.08), rng.uniform(0.16, 0.22));
  p = p.cwiseMax(e.workspace_lo).cwiseMin(e.workspace_hi);
  return {p, Vec3(p.x(), -p.y(), p.z())};
}

HandTarget PickScript::step(const TaskState& s, int hand, const Vec3& obj, double yaw, double grasp_z, bool carry,
                            const Vec3& place, double carry_z, bool* done) {
  HandTarget t;
  t.yaw = yaw;
  const Vec3 above(obj.x(), obj.y(), grasp_z + 0.08);
  const Vec3 grasp(obj.x(), obj.y(), grasp_z);
  ++sc.steps;
  switch (sc.phase) {
    case 0:
      t.pos = above;
      t.grip = 0;
      if (reached(s, hand, above, 0.012) && yaw_reached(s, hand, yaw, 0.08)) sc.next();
      break;
    case 1:
      t.pos = grasp;
      t.grip = 0;
      if (reached(s, hand, grasp, 0.007)) sc.next();
      if (sc.steps > 8 * s.hz) sc.reset();  // stuck: try again from above
      break;
    case 2:
      t.pos = grasp;
      t.grip = 1;
      if (sc.steps >= hold_steps(s, 0.4)) {
        sc.next();
        lift_from_ = grasp;
      }
      break;
    case 3:
      t.pos = Vec3(lift_from_.x(), lift_from_.y(), carry_z);
      t.grip = 1;
      if (reached(s, hand, t.pos, 0.02)) sc.next();
      break;
    case 4:
      if (!carry) {
        t.pos = Vec3(lift_from_.x(), lift_from_.y(), carry_z);
        t.grip = 1;
        *done = true;
        break;
      }
      t.pos = Vec3(place.x(), place.y(), carry_z);
      t.grip = 1;
      if (reached(s, hand, t.pos, 0.01)) sc.next();
      break;
    case 5:
      t.pos = place;
      t.grip = 1;
      if (reached(s, hand, place, 0.007)) sc.next();
      break;
    case 6:
      t.pos = place;
      t.grip = 0;
      if (sc.steps >= hold_steps(s, 0.3)) sc.next();
      break;
    default:
      t.pos = place + Vec3(0, 0, 0.08);
      t.grip = 0;
      *done = reached(s, hand, t.pos, 0.02);
      break;
  }
  if (sc.phase >= 3)
    t.yaw = carry_yaw_;
  else
    carry_yaw_ = yaw;
  return t;
}

}  // namespace rold::sim::detail
