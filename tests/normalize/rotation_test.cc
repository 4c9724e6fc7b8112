#include "rold/normalize/rotation.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace rold::normalize {
namespace {

TEST(Rotation, EulerMatrixRoundTrip) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> a(-M_PI, M_PI), p(-M_PI / 2 + 1e-3, M_PI / 2 - 1e-3);
  for (int i = 0; i < 1000; ++i) {
    Eigen::Vector3d rpy(a(rng), p(rng), a(rng));
    Eigen::Vector3d back = matrix_to_euler(euler_to_matrix(rpy));
    EXPECT_LT((back - rpy).norm(), 1e-9) << rpy.transpose();
  }
}

TEST(Rotation, ConventionIsExtrinsicXyz) {
  // A pure yaw of 90 degrees turns x into y.
  Eigen::Matrix3d r = euler_to_matrix({0, 0, M_PI / 2});
  EXPECT_LT((r * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitY()).norm(), 1e-12);
  // Roll then pitch then yaw, each about the fixed axes.
  Eigen::Matrix3d expected = (Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()) *
                              Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitY()) *
                              Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitX()))
                                 .toRotationMatrix();
  EXPECT_LT((euler_to_matrix({0.1, 0.2, 0.3}) - expected).norm(), 1e-12);
}

TEST(Rotation, EveryRepresentationRoundTrips) {
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0, 1);
  for (RotationRepr r : {RotationRepr::kEuler, RotationRepr::kEulerDegrees, RotationRepr::kQuaternionXyzw,
                         RotationRepr::kQuaternionWxyz, RotationRepr::kAxisAngle, RotationRepr::kMatrix}) {
    for (int i = 0; i < 200; ++i) {
      Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
      q.normalize();
      Eigen::Matrix3d m = q.toRotationMatrix();
      double v[9];
      matrix_to_rotation(r, m, v);
      Eigen::Matrix3d back = rotation_to_matrix(r, v);
      EXPECT_LT((back - m).norm(), 1e-9) << rotation_repr_name(r);
    }
  }
}

TEST(Rotation, KnownValues) {
  // Quaternion (x, y, z, w) of 0.5 rad about z -> Euler (0, 0, 0.5).
  double q[4] = {0, 0, std::sin(0.25), std::cos(0.25)};
  Eigen::Vector3d e = matrix_to_euler(rotation_to_matrix(RotationRepr::kQuaternionXyzw, q));
  EXPECT_NEAR(e[0], 0, 1e-12);
  EXPECT_NEAR(e[1], 0, 1e-12);
  EXPECT_NEAR(e[2], 0.5, 1e-12);
  double wxyz[4] = {std::cos(0.25), 0, std::sin(0.25), 0};  // 0.5 rad about y
  e = matrix_to_euler(rotation_to_matrix(RotationRepr::kQuaternionWxyz, wxyz));
  EXPECT_NEAR(e[1], 0.5, 1e-12);
  double aa[3] = {0.2, 0, 0};  // 0.2 rad about x
  e = matrix_to_euler(rotation_to_matrix(RotationRepr::kAxisAngle, aa));
  EXPECT_NEAR(e[0], 0.2, 1e-12);
  double deg[3] = {0, 0, 90};
  e = matrix_to_euler(rotation_to_matrix(RotationRepr::kEulerDegrees, deg));
  EXPECT_NEAR(e[2], M_PI / 2, 1e-12);
  // Zero quaternion is the identity rather than NaN.
  double zero[4] = {0, 0, 0, 0};
  EXPECT_LT((rotation_to_matrix(RotationRepr::kQuaternionXyzw, zero) - Eigen::Matrix3d::Identity()).norm(), 1e-12);
}

TEST(Rotation, DeltaComposes) {
  Eigen::Matrix3d a = euler_to_matrix({0.1, -0.2, 0.3});
  Eigen::Vector3d d(0.05, 0.02, -0.04);
  Eigen::Matrix3d b = euler_to_matrix(d) * a;
  EXPECT_LT((delta_euler(a, b) - d).norm(), 1e-12);
}

TEST(Rotation, GimbalLock) {
  Eigen::Matrix3d m = euler_to_matrix({0.0, M_PI / 2, 0.4});
  EXPECT_LT((euler_to_matrix(matrix_to_euler(m)) - m).norm(), 1e-6);
}

TEST(Rotation, ParseNames) {
  EXPECT_EQ(*parse_rotation_repr("quaternion_wxyz"), RotationRepr::kQuaternionWxyz);
  EXPECT_EQ(parse_rotation_repr("quat").status().message(),
            "unknown rotation representation 'quat' (expected none, euler, euler_degrees, quaternion_xyzw, "
            "quaternion_wxyz, axis_angle or matrix)");
}

}  // namespace
}  // namespace rold::normalize
