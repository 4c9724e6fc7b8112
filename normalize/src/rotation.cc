#include "rold/normalize/rotation.h"

#include <algorithm>
#include <cmath>

namespace rold::normalize {

const char* rotation_repr_name(RotationRepr r) {
  switch (r) {
    case RotationRepr::kNone: return "none";
    case RotationRepr::kEuler: return "euler";
    case RotationRepr::kEulerDegrees: return "euler_degrees";
    case RotationRepr::kQuaternionXyzw: return "quaternion_xyzw";
    case RotationRepr::kQuaternionWxyz: return "quaternion_wxyz";
    case RotationRepr::kAxisAngle: return "axis_angle";
    case RotationRepr::kMatrix: return "matrix";
  }
  return "none";
}

Result<RotationRepr> parse_rotation_repr(std::string_view name) {
  for (RotationRepr r : {RotationRepr::kNone, RotationRepr::kEuler, RotationRepr::kEulerDegrees,
                         RotationRepr::kQuaternionXyzw, RotationRepr::kQuaternionWxyz, RotationRepr::kAxisAngle,
                         RotationRepr::kMatrix})
    if (name == rotation_repr_name(r)) return r;
  if (name == "quaternion") return RotationRepr::kQuaternionXyzw;
  return invalid_argument("unknown rotation representation '" + std::string(name) +
                          "' (expected none, euler, euler_degrees, quaternion_xyzw, quaternion_wxyz, "
                          "axis_angle or matrix)");
}

int rotation_size(RotationRepr r) {
  switch (r) {
    case RotationRepr::kNone: return 0;
    case RotationRepr::kEuler:
    case RotationRepr::kEulerDegrees:
    case RotationRepr::kAxisAngle: return 3;
    case RotationRepr::kQuaternionXyzw:
    case RotationRepr::kQuaternionWxyz: return 4;
    case RotationRepr::kMatrix: return 9;
  }
  return 0;
}

Eigen::Matrix3d euler_to_matrix(const Eigen::Vector3d& rpy) {
  return (Eigen::AngleAxisd(rpy[2], Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(rpy[1], Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(rpy[0], Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

Eigen::Vector3d matrix_to_euler(const Eigen::Matrix3d& r) {
  // R = Rz(y) Ry(p) Rx(r): r20 = -sin p, r21 = cos p sin r, r22 = cos p cos r,
  // r10 = sin y cos p, r00 = cos y cos p.
  double sp = std::clamp(-r(2, 0), -1.0, 1.0);
  double pitch = std::asin(sp);
  double roll, yaw;
  if (std::abs(sp) < 1.0 - 1e-9) {
    roll = std::atan2(r(2, 1), r(2, 2));
    yaw = std::atan2(r(1, 0), r(0, 0));
  } else {  // gimbal lock: put the whole rotation about z into yaw
    roll = 0.0;
    yaw = std::atan2(-r(0, 1), r(1, 1));
  }
  return {roll, pitch, yaw};
}

Eigen::Matrix3d rotation_to_matrix(RotationRepr r, const double* v) {
  switch (r) {
    case RotationRepr::kNone: return Eigen::Matrix3d::Identity();
    case RotationRepr::kEuler: return euler_to_matrix({v[0], v[1], v[2]});
    case RotationRepr::kEulerDegrees: {
      constexpr double k = M_PI / 180.0;
      return euler_to_matrix({v[0] * k, v[1] * k, v[2] * k});
    }
    case RotationRepr::kQuaternionXyzw:
    case RotationRepr::kQuaternionWxyz: {
      Eigen::Quaterniond q = r == RotationRepr::kQuaternionXyzw ? Eigen::Quaterniond(v[3], v[0], v[1], v[2])
                                                                : Eigen::Quaterniond(v[0], v[1], v[2], v[3]);
      if (q.norm() < 1e-12) return Eigen::Matrix3d::Identity();
      return q.normalized().toRotationMatrix();
    }
    case RotationRepr::kAxisAngle: {
      Eigen::Vector3d w(v[0], v[1], v[2]);
      double angle = w.norm();
      if (angle < 1e-12) return Eigen::Matrix3d::Identity();
      return Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
    }
    case RotationRepr::kMatrix: {
      Eigen::Matrix3d m;
      m << v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8];
      return m;
    }
  }
  return Eigen::Matrix3d::Identity();
}

void matrix_to_rotation(RotationRepr r, const Eigen::Matrix3d& m, double* out) {
  switch (r) {
    case RotationRepr::kNone: return;
    case RotationRepr::kEuler:
    case RotationRepr::kEulerDegrees: {
      Eigen::Vector3d e = matrix_to_euler(m);
      double k = r == RotationRepr::kEulerDegrees ? 180.0 / M_PI : 1.0;
      for (int i = 0; i < 3; ++i) out[i] = e[i] * k;
      return;
    }
    case RotationRepr::kQuaternionXyzw:
    case RotationRepr::kQuaternionWxyz: {
      Eigen::Quaterniond q(m);
      if (q.w() < 0) q.coeffs() *= -1;
      if (r == RotationRepr::kQuaternionXyzw) {
        out[0] = q.x(); out[1] = q.y(); out[2] = q.z(); out[3] = q.w();
      } else {
        out[0] = q.w(); out[1] = q.x(); out[2] = q.y(); out[3] = q.z();
      }
      return;
    }
    case RotationRepr::kAxisAngle: {
      Eigen::AngleAxisd aa(m);
      Eigen::Vector3d w = aa.axis() * aa.angle();
      for (int i = 0; i < 3; ++i) out[i] = w[i];
      return;
    }
    case RotationRepr::kMatrix:
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) out[i * 3 + j] = m(i, j);
      return;
  }
}

Eigen::Vector3d delta_euler(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return matrix_to_euler(b * a.transpose());
}

}  // namespace rold::normalize
