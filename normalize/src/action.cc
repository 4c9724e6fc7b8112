#include "rold/normalize/action.h"

#include <cmath>

namespace rold::normalize {

const char* gripper_kind_name(GripperConvention::Kind k) {
  switch (k) {
    case GripperConvention::Kind::kNone: return "none";
    case GripperConvention::Kind::kBinary: return "binary";
    case GripperConvention::Kind::kContinuous: return "continuous";
    case GripperConvention::Kind::kRelative: return "relative";
  }
  return "none";
}

Result<GripperConvention::Kind> parse_gripper_kind(const std::string& name) {
  using K = GripperConvention::Kind;
  for (K k : {K::kNone, K::kBinary, K::kContinuous, K::kRelative})
    if (name == gripper_kind_name(k)) return k;
  return invalid_argument("unknown gripper kind '" + name + "' (expected none, binary, continuous or relative)");
}

void map_gripper(const GripperConvention& g, const double* raw, int64_t steps, float* out, int stride) {
  using K = GripperConvention::Kind;
  if (g.kind == K::kNone) {
    for (int64_t t = 0; t < steps; ++t) out[t * stride] = 0.f;
    return;
  }
  if (g.kind == K::kRelative) {
    float state = -1.f;  // open until the first command
    for (int64_t t = 0; t < steps; ++t) {
      double v = raw[t];
      if (std::abs(v) > g.threshold) {
        bool closes = (v > 0) == g.close_is_positive;
        state = closes ? 1.f : -1.f;
      }
      out[t * stride] = state;
    }
    return;
  }
  for (int64_t t = 0; t < steps; ++t) {
    bool high = raw[t] > g.threshold;
    bool closed = high == g.close_is_positive;
    out[t * stride] = closed ? 1.f : -1.f;
  }
}

int64_t gripper_violations(const GripperConvention& g, const double* raw, int64_t steps) {
  using K = GripperConvention::Kind;
  if (g.kind == K::kNone) return 0;
  int64_t bad = 0;
  for (int64_t t = 0; t < steps; ++t) {
    double v = raw[t];
    if (!std::isfinite(v) || v < g.low - g.tolerance || v > g.high + g.tolerance) {
      ++bad;
      continue;
    }
    if (g.kind == K::kBinary && std::abs(v - g.low) > g.tolerance && std::abs(v - g.high) > g.tolerance) ++bad;
  }
  return bad;
}

std::array<uint8_t, kActionDim> ActionMapping::mask() const {
  std::array<uint8_t, kActionDim> m{};
  for (int s = 0; s < 3; ++s) m[s] = index[s] >= 0;
  bool euler = rotation == RotationRepr::kEuler || rotation == RotationRepr::kEulerDegrees;
  for (int s = 3; s < 6; ++s) m[s] = euler ? index[s] >= 0 : (rotation != RotationRepr::kNone);
  m[kGripperSlot] = index[kGripperSlot] >= 0 && gripper.kind != GripperConvention::Kind::kNone;
  return m;
}

Status ActionMapping::check(int source_dim) const {
  static const char* kSlot[kActionDim] = {"x", "y", "z", "roll", "pitch", "yaw", "gripper"};
  for (int s = 0; s < kActionDim; ++s) {
    if (index[s] < -1 || index[s] >= source_dim)
      return invalid_argument(std::string("slot ") + kSlot[s] + " maps source dimension " + std::to_string(index[s]) +
                              ", but the source action has " + std::to_string(source_dim) + " dimensions");
  }
  bool euler = rotation == RotationRepr::kEuler || rotation == RotationRepr::kEulerDegrees;
  if (!euler && rotation != RotationRepr::kNone) {
    int n = rotation_size(rotation);
    if (rotation_offset < 0 || rotation_offset + n > source_dim)
      return invalid_argument(std::string("rotation ") + rotation_repr_name(rotation) + " needs " + std::to_string(n) +
                              " source dimensions from offset " + std::to_string(rotation_offset) +
                              ", but the source action has " + std::to_string(source_dim));
    for (int s = 3; s < 6; ++s)
      if (index[s] >= 0)
        return invalid_argument(std::string("slot ") + kSlot[s] + " has an index although the rotation is " +
                                rotation_repr_name(rotation) + " (use rotation_offset)");
  }
  if (euler && absolute)
    for (int s = 3; s < 6; ++s)
      if (index[s] < 0)
        return invalid_argument("an absolute Euler rotation needs all of roll, pitch and yaw");
  if ((index[kGripperSlot] >= 0) != (gripper.kind != GripperConvention::Kind::kNone))
    return invalid_argument("the gripper slot and the gripper convention must be declared together");
  return {};
}

Status map_action(const ActionMapping& m, const std::vector<double>& src, int d, int64_t steps,
                  std::vector<float>* action, std::vector<uint8_t>* mask) {
  ROLD_RETURN_IF_ERROR(m.check(d));
  if (static_cast<int64_t>(src.size()) != steps * d)
    return data_error("source action has " + std::to_string(src.size()) + " values, expected " +
                      std::to_string(steps) + " x " + std::to_string(d));
  action->assign(static_cast<size_t>(steps) * kActionDim, 0.f);
  mask->resize(static_cast<size_t>(steps) * kActionDim);
  auto mk = m.mask();
  for (int64_t t = 0; t < steps; ++t)
    for (int s = 0; s < kActionDim; ++s) (*mask)[t * kActionDim + s] = mk[s];
  auto row = [&](int64_t t) { return src.data() + t * d; };

  // Position.
  for (int s = 0; s < 3; ++s) {
    if (m.index[s] < 0) continue;
    for (int64_t t = 0; t < steps; ++t) {
      double v = row(t)[m.index[s]];
      if (m.absolute) v = t + 1 < steps ? row(t + 1)[m.index[s]] - v : 0.0;
      (*action)[t * kActionDim + s] = static_cast<float>(v * m.scale[s]);
    }
  }
  // Rotation.
  bool euler = m.rotation == RotationRepr::kEuler || m.rotation == RotationRepr::kEulerDegrees;
  if (m.rotation != RotationRepr::kNone) {
    double deg = m.rotation == RotationRepr::kEulerDegrees ? M_PI / 180.0 : 1.0;
    if (euler && !m.absolute) {
      for (int s = 3; s < 6; ++s) {
        if (m.index[s] < 0) continue;
        for (int64_t t = 0; t < steps; ++t)
          (*action)[t * kActionDim + s] = static_cast<float>(row(t)[m.index[s]] * deg * m.scale[s]);
      }
    } else {
      auto matrix_at = [&](int64_t t) {
        if (euler) {
          double e[3] = {row(t)[m.index[3]], row(t)[m.index[4]], row(t)[m.index[5]]};
          return rotation_to_matrix(m.rotation, e);
        }
        return rotation_to_matrix(m.rotation, row(t) + m.rotation_offset);
      };
      for (int64_t t = 0; t < steps; ++t) {
        Eigen::Vector3d e;
        if (m.absolute) {
          e = t + 1 < steps ? delta_euler(matrix_at(t), matrix_at(t + 1)) : Eigen::Vector3d::Zero();
        } else {
          e = matrix_to_euler(matrix_at(t));
        }
        for (int k = 0; k < 3; ++k) (*action)[t * kActionDim + 3 + k] = static_cast<float>(e[k] * m.scale[3 + k]);
      }
    }
  }
  // Gripper.
  if (m.index[kGripperSlot] >= 0) {
    std::vector<double> g(static_cast<size_t>(steps));
    for (int64_t t = 0; t < steps; ++t) g[t] = row(t)[m.index[kGripperSlot]];
    map_gripper(m.gripper, g.data(), steps, action->data() + kGripperSlot, kActionDim);
  }
  return {};
}

}  // namespace rold::normalize
