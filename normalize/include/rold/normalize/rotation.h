// Rotation representations and their conversion to the unified delta Euler angles
// (roll, pitch, yaw; R = Rz(yaw) * Ry(pitch) * Rx(roll), i.e. extrinsic x-y-z), with Eigen.
#pragma once

#include <string>
#include <string_view>

#include <Eigen/Geometry>

#include "rold/shards/status.h"

namespace rold::normalize {

enum class RotationRepr {
  kNone,           // no rotation in the source action
  kEuler,          // roll, pitch, yaw in radians (3 values)
  kEulerDegrees,   // the same in degrees (3 values)
  kQuaternionXyzw, // x, y, z, w (4 values; scipy / ROS order)
  kQuaternionWxyz, // w, x, y, z (4 values; Eigen / MuJoCo order)
  kAxisAngle,      // rotation vector: axis * angle in radians (3 values)
  kMatrix,         // 3x3 row-major (9 values)
};

// "none", "euler", "euler_degrees", "quaternion_xyzw", "quaternion_wxyz", "axis_angle", "matrix".
const char* rotation_repr_name(RotationRepr r);
Result<RotationRepr> parse_rotation_repr(std::string_view name);
int rotation_size(RotationRepr r);  // number of source values (0 for kNone)

Eigen::Matrix3d euler_to_matrix(const Eigen::Vector3d& rpy);
// Inverse of euler_to_matrix with pitch in [-pi/2, pi/2] and roll, yaw in (-pi, pi].
Eigen::Vector3d matrix_to_euler(const Eigen::Matrix3d& r);

// The rotation matrix of `size` values v in representation r (quaternions are normalized;
// a zero quaternion is the identity).
Eigen::Matrix3d rotation_to_matrix(RotationRepr r, const double* v);
// The rotation expressed in representation r (inverse of rotation_to_matrix).
void matrix_to_rotation(RotationRepr r, const Eigen::Matrix3d& m, double* out);

// The world-frame rotation taking a to b: b * a^T, as Euler angles.
Eigen::Vector3d delta_euler(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b);

}  // namespace rold::normalize
