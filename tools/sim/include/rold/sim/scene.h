// MJCF scenes built in code: a table (or a floor for the mobile base), the embodiment's
// robot, fixed cameras, and the task's objects. Table top is z = 0; the robot stands at -x.
#pragma once

#include <string>

#include "rold/sim/embodiment.h"

namespace rold::sim {

// MuJoCo camera names of the mounts (wrist cameras hang on hand0 / hand1).
const char* camera_name(CameraMount mount);

// The whole MJCF document. objects_xml goes inside <worldbody>; offscreen buffer sizes
// must cover every image that will be rendered.
std::string build_scene_xml(const EmbodimentSpec& robot, const std::string& objects_xml,
                            int offscreen_width, int offscreen_height);

// "x y z" with fixed precision (MJCF attribute text).
std::string xyz(const Vec3& v);

// Names of the robot's parts in the built model.
inline constexpr const char* kHandBody[2] = {"hand0", "hand1"};
inline constexpr const char* kEeSite[2] = {"ee0", "ee1"};
inline constexpr const char* kArmJoints[5] = {"arm_yaw", "arm_shoulder", "arm_elbow", "arm_wrist", "arm_roll"};
inline constexpr double kSimTimestep = 0.002;
inline constexpr double kPalmHalfHeight = 0.015;

}  // namespace rold::sim
