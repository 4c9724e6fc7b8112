#include "rold/sim/scene.h"

#include <cstdio>
#include <sstream>

namespace rold::sim {

namespace {

std::string fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.5g", v);
  return buf;
}

std::string rgba(const std::array<float, 4>& c) {
  return fmt(c[0]) + " " + fmt(c[1]) + " " + fmt(c[2]) + " " + fmt(c[3]);
}

// xyaxes of a camera at pos looking at target (MuJoCo cameras look along -z, y up).
std::string lookat(const Vec3& pos, const Vec3& target, const Vec3& up = Vec3::UnitZ()) {
  const Vec3 f = (target - pos).normalized();
  Vec3 x = f.cross(up);
  if (x.norm() < 1e-6) x = Vec3::UnitX();
  x.normalize();
  const Vec3 y = x.cross(f);
  return xyz(x) + " " + xyz(y);
}

// A parallel gripper: palm at the body origin, fingers along the body's +z (which points
// down in the world when the hand body carries quat "0 1 0 0"), the ee site between the
// fingertips, closing along the body's y axis.
std::string gripper_xml(const EmbodimentSpec& e, int k, bool wrist_camera) {
  const double L = e.finger_length, open = e.finger_open_half, w = e.finger_width;
  std::ostringstream s;
  const std::string K = std::to_string(k);
  s << "<geom name=\"palm" << K << "\" type=\"box\" size=\"" << fmt(w + 0.012) << " " << fmt(open + 0.018) << " "
    << fmt(kPalmHalfHeight) << "\" rgba=\"" << rgba(e.rgba) << "\" mass=\"0.3\"/>\n";
  s << "<site name=\"ee" << K << "\" pos=\"0 0 " << fmt(kPalmHalfHeight + L - 0.012)
    << "\" size=\"0.005\" rgba=\"1 0 0 0\"/>\n";
  for (int side = 0; side < 2; ++side) {
    const double sign = side == 0 ? 1.0 : -1.0;
    const std::string n = std::string(side == 0 ? "fl" : "fr") + K;
    s << "<body name=\"" << n << "\" pos=\"0 0 " << fmt(kPalmHalfHeight + L / 2) << "\">\n"
      << "  <joint name=\"" << n << "\" type=\"slide\" axis=\"0 " << fmt(sign) << " 0\" range=\"0 " << fmt(open)
      << "\" damping=\"4\" armature=\"0.01\"/>\n"
      << "  <geom name=\"" << n << "\" type=\"box\" size=\"" << fmt(w) << " 0.006 " << fmt(L / 2) << "\" pos=\"0 "
      << fmt(sign * 0.006) << " 0\" friction=\"1.6 0.02 0.001\" condim=\"4\" mass=\"0.05\" rgba=\"0.3 0.3 0.3 1\"/>\n"
      << "</body>\n";
  }
  if (wrist_camera) {
    // In the hand frame: behind (-x) and above (-z) the palm, looking at the fingertips.
    const Vec3 pos(-0.085, 0, -0.05), target(0.03, 0, kPalmHalfHeight + L + 0.05);
    s << "<camera name=\"wrist" << K << "\" pos=\"" << xyz(pos) << "\" xyaxes=\""
      << lookat(pos, target, Vec3(0, 0, -1)) << "\" fovy=\"75\"/>\n";
  }
  return s.str();
}

std::string actuators_for_gripper(const EmbodimentSpec& e, int k) {
  std::ostringstream s;
  for (const char* side : {"fl", "fr"}) {
    s << "<position name=\"" << side << k << "\" joint=\"" << side << k << "\" kp=\"400\" ctrlrange=\"0 "
      << fmt(e.finger_open_half) << "\" forcerange=\"-12 12\"/>\n";
  }
  return s.str();
}

bool has_mount(const EmbodimentSpec& e, CameraMount m) {
  for (auto c : e.cameras)
    if (c == m) return true;
  return false;
}

}  // namespace

std::string xyz(const Vec3& v) { return fmt(v.x()) + " " + fmt(v.y()) + " " + fmt(v.z()); }

const char* camera_name(CameraMount mount) {
  switch (mount) {
    case CameraMount::kFront: return "front";
    case CameraMount::kSide: return "side";
    case CameraMount::kTop: return "top";
    case CameraMount::kOverShoulder: return "over_shoulder";
    case CameraMount::kWrist: return "wrist0";
    case CameraMount::kWrist2: return "wrist1";
    case CameraMount::kBaseFront: return "base_front";
  }
  return "?";
}

std::string build_scene_xml(const EmbodimentSpec& e, const std::string& objects_xml, int offscreen_width,
                            int offscreen_height) {
  const bool mobile = e.control == ControlKind::kWheeledBase;
  std::ostringstream s;
  s << "<mujoco model=\"rold_" << e.name << "\">\n"
    << "<compiler angle=\"radian\" autolimits=\"true\"/>\n"
    << "<option timestep=\"" << fmt(kSimTimestep) << "\" cone=\"elliptic\" impratio=\"5\"/>\n"
    << "<size njmax=\"600\" nconmax=\"150\"/>\n"
    << "<visual><global offwidth=\"" << offscreen_width << "\" offheight=\"" << offscreen_height << "\"/>"
    << "<quality shadowsize=\"0\" offsamples=\"0\"/>"
    << "<headlight ambient=\"0.45 0.45 0.45\" diffuse=\"0.5 0.5 0.5\" specular=\"0.1 0.1 0.1\"/></visual>\n"
    << "<asset>\n"
    << "<texture name=\"grid\" type=\"2d\" builtin=\"checker\" rgb1=\"0.22 0.26 0.3\" rgb2=\"0.3 0.34 0.38\" "
       "width=\"64\" height=\"64\"/>\n"
    << "<material name=\"grid\" texture=\"grid\" texrepeat=\"10 10\"/>\n"
    << "<texture name=\"wood\" type=\"2d\" builtin=\"checker\" rgb1=\"0.62 0.5 0.38\" rgb2=\"0.58 0.46 0.35\" "
       "width=\"32\" height=\"32\"/>\n"
    << "<material name=\"wood\" texture=\"wood\" texrepeat=\"6 8\"/>\n"
    << "</asset>\n"
    << "<default><geom solref=\"0.01 1\" solimp=\"0.95 0.99 0.001\"/></default>\n"
    << "<worldbody>\n"
    << "<light directional=\"true\" pos=\"0.5 0.3 2.5\" dir=\"-0.2 -0.1 -1\" diffuse=\"0.5 0.5 0.5\" "
       "castshadow=\"false\"/>\n";
  if (mobile) {
    s << "<geom name=\"floor\" type=\"plane\" size=\"3 3 0.1\" material=\"grid\"/>\n"
      << "<camera name=\"top\" pos=\"0 0 3.6\" xyaxes=\"1 0 0 0 1 0\" fovy=\"55\"/>\n";
  } else {
    s << "<geom name=\"floor\" type=\"plane\" pos=\"0 0 -0.75\" size=\"3 3 0.1\" material=\"grid\"/>\n"
      << "<geom name=\"table\" type=\"box\" pos=\"0 0 -0.025\" size=\"0.45 0.6 0.025\" material=\"wood\" "
         "friction=\"1 0.01 0.001\"/>\n";
    const Vec3 look(0.0, 0.0, 0.05);
    s << "<camera name=\"front\" pos=\"0.85 0 0.55\" xyaxes=\"" << lookat({0.85, 0, 0.55}, look) << "\" fovy=\"45\"/>\n"
      << "<camera name=\"side\" pos=\"0.05 -0.85 0.5\" xyaxes=\"" << lookat({0.05, -0.85, 0.5}, look)
      << "\" fovy=\"45\"/>\n"
      << "<camera name=\"top\" pos=\"0 0 1.15\" xyaxes=\"0 -1 0 1 0 0\" fovy=\"45\"/>\n"
      << "<camera name=\"over_shoulder\" pos=\"" << xyz(e.base_pos + Vec3(-0.15, 0.0, 0.65)) << "\" xyaxes=\""
      << lookat(e.base_pos + Vec3(-0.15, 0.0, 0.65), Vec3(0.05, 0, 0)) << "\" fovy=\"50\"/>\n";
  }

  std::ostringstream act, eq;
  const Quat down(0, 1, 0, 0);  // w x y z: 180 degrees about x, fingers point down
  const double hand_z = 0.2 + kPalmHalfHeight + e.finger_length;
  switch (e.control) {
    case ControlKind::kMocapHand:
    case ControlKind::kBimanual:
      // A dynamic hand welded to a mocap target (a teleported kinematic hand would not
      // carry objects by friction: MuJoCo friction acts on velocities).
      for (int k = 0; k < (e.control == ControlKind::kBimanual ? 2 : 1); ++k) {
        const double y = e.control == ControlKind::kBimanual ? (k == 0 ? -0.22 : 0.22) : 0.0;
        const std::string pos = "0 " + fmt(y) + " " + fmt(hand_z);
        s << "<body name=\"mocap" << k << "\" mocap=\"true\" pos=\"" << pos << "\" quat=\"0 1 0 0\"/>\n"
          << "<body name=\"hand" << k << "\" pos=\"" << pos << "\" quat=\"0 1 0 0\">\n<freejoint name=\"hand" << k
          << "\"/>\n"
          << gripper_xml(e, k, has_mount(e, k == 0 ? CameraMount::kWrist : CameraMount::kWrist2)) << "</body>\n";
        act << actuators_for_gripper(e, k);
        eq << "<weld body1=\"mocap" << k << "\" body2=\"hand" << k << "\" solref=\"0.004 1\"/>\n";
      }
      break;
    case ControlKind::kJointArm: {
      // Base yaw, shoulder/elbow/wrist pitch (about y), wrist roll about the hand's axis.
      const char* link = "rgba=\"0.25 0.25 0.3 1\" contype=\"0\" conaffinity=\"0\"";
      s << "<body name=\"arm_base\" pos=\"" << xyz(e.base_pos) << "\">\n"
        << "<geom type=\"cylinder\" size=\"0.06 0.175\" pos=\"0 0 0.175\" " << link << " mass=\"2\"/>\n"
        << "<joint name=\"arm_yaw\" type=\"hinge\" axis=\"0 0 1\" range=\"-1.6 1.6\" damping=\"5\" armature=\"0.05\"/>\n"
        << "<body name=\"arm_l1\" pos=\"0 0 0.35\">\n"
        << "<joint name=\"arm_shoulder\" type=\"hinge\" axis=\"0 1 0\" range=\"-1.6 1.6\" damping=\"5\" "
           "armature=\"0.05\"/>\n"
        << "<geom type=\"capsule\" fromto=\"0 0 0 0.4 0 0\" size=\"0.03\" " << link << " mass=\"0.1\"/>\n"
        << "<body name=\"arm_l2\" pos=\"0.4 0 0\">\n"
        << "<joint name=\"arm_elbow\" type=\"hinge\" axis=\"0 1 0\" range=\"-2.6 2.6\" damping=\"5\" armature=\"0.05\"/>\n"
        << "<geom type=\"capsule\" fromto=\"0 0 0 0.4 0 0\" size=\"0.025\" " << link << " mass=\"0.1\"/>\n"
        << "<body name=\"arm_l3\" pos=\"0.4 0 0\">\n"
        << "<joint name=\"arm_wrist\" type=\"hinge\" axis=\"0 1 0\" range=\"-2.6 2.6\" damping=\"5\" armature=\"0.05\"/>\n"
        << "<geom type=\"capsule\" fromto=\"0 0 0 0 0 -0.05\" size=\"0.022\" " << link << " mass=\"0.05\"/>\n"
        << "<body name=\"hand0\" pos=\"0 0 -0.07\" quat=\"0 1 0 0\">\n"
        << "<joint name=\"arm_roll\" type=\"hinge\" axis=\"0 0 1\" range=\"-3.1 3.1\" damping=\"3\" armature=\"0.05\"/>\n"
        << gripper_xml(e, 0, has_mount(e, CameraMount::kWrist))
        << "</body></body></body></body></body>\n";
      for (const char* j : kArmJoints)
        act << "<position name=\"" << j << "\" joint=\"" << j << "\" kp=\"300\"/>\n";
      act << actuators_for_gripper(e, 0);
      break;
    }
    case ControlKind::kPlanarPusher:
      s << "<body name=\"hand0\" mocap=\"true\" pos=\"0 0 0.03\">\n"
        << "<geom name=\"pusher\" type=\"cylinder\" size=\"0.02 0.025\" rgba=\"" << rgba(e.rgba) << "\"/>\n"
        << "<geom type=\"cylinder\" size=\"0.008 0.08\" pos=\"0 0 0.1\" rgba=\"0.3 0.3 0.3 1\" contype=\"0\" "
           "conaffinity=\"0\"/>\n"
        << "<site name=\"ee0\" pos=\"0 0 0\" size=\"0.005\" rgba=\"1 0 0 0\"/>\n"
        << "</body>\n";
      break;
    case ControlKind::kWheeledBase:
      s << "<body name=\"hand0\" mocap=\"true\" pos=\"0 0 0.08\">\n"
        << "<geom type=\"box\" size=\"0.2 0.15 0.06\" rgba=\"" << rgba(e.rgba) << "\"/>\n"
        << "<geom type=\"cylinder\" size=\"0.02 0.4\" pos=\"-0.05 0 0.45\" rgba=\"0.2 0.2 0.2 1\"/>\n"
        << "<site name=\"ee0\" pos=\"0 0 0\" size=\"0.005\" rgba=\"1 0 0 0\"/>\n"
        << "<camera name=\"base_front\" pos=\"0.0 0 0.8\" xyaxes=\"" << lookat({0, 0, 0.8}, {1.2, 0, 0})
        << "\" fovy=\"70\"/>\n"
        << "</body>\n";
      break;
  }
  (void)down;
  s << objects_xml << "</worldbody>\n";
  const std::string acts = act.str();
  if (!acts.empty()) s << "<actuator>\n" << acts << "</actuator>\n";
  const std::string eqs = eq.str();
  if (!eqs.empty()) s << "<equality>\n" << eqs << "</equality>\n";
  s << "</mujoco>\n";
  return s.str();
}

}  // namespace rold::sim
