// The unified 7-D action [dx, dy, dz, droll, dpitch, dyaw, gripper] and its mask of real
// dimensions, mapped from a subset's source action as its registry entry declares: index
// mapping, rotation representation, absolute -> delta, scale, gripper convention
// (+1 = close, -1 = open after mapping).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "rold/normalize/rotation.h"
#include "rold/shards/status.h"

namespace rold::normalize {

inline constexpr int kActionDim = 7;
inline constexpr int kGripperSlot = 6;
// The unified dimensions' names, as the manifest's normalization section and the report write them.
inline constexpr const char* kActionDimNames[kActionDim] = {"dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"};

// How a source gripper signal encodes open/close.
struct GripperConvention {
  enum class Kind { kNone, kBinary, kContinuous, kRelative };
  Kind kind = Kind::kNone;
  // Absolute signals: true when a high raw value means closed. Relative signals: true when
  // a positive command closes.
  bool close_is_positive = true;
  // Absolute: raw values above (close_is_positive) or below the threshold mean closed.
  // Relative: commands with |value| <= threshold mean "no change".
  double threshold = 0.5;
  // The range the raw signal must stay in; a binary signal must sit at one of its ends.
  double low = 0.0, high = 1.0;
  double tolerance = 1e-3;
};

const char* gripper_kind_name(GripperConvention::Kind k);  // none binary continuous relative
Result<GripperConvention::Kind> parse_gripper_kind(const std::string& name);

// Maps a raw gripper signal (T values) to +1 (close) / -1 (open) per step. Relative signals
// are integrated: the state holds the last command beyond the threshold, open before any.
void map_gripper(const GripperConvention& g, const double* raw, int64_t steps, float* out, int stride);

// Counts the raw values that break the declared convention (outside [low, high] by more
// than the tolerance, or, for a binary signal, not at one of its ends).
int64_t gripper_violations(const GripperConvention& g, const double* raw, int64_t steps);

struct ActionMapping {
  // Source dimension (0-based index into the concatenated source action) per unified slot
  // [x, y, z, roll, pitch, yaw, gripper]; -1 = absent (zero-filled and masked). For a
  // rotation other than Euler, slots 3..5 are computed from `rotation_offset` instead.
  std::array<int, kActionDim> index = {-1, -1, -1, -1, -1, -1, -1};
  RotationRepr rotation = RotationRepr::kNone;
  int rotation_offset = -1;  // first source dimension of a non-Euler rotation
  // The source is an absolute pose: delta_t = pose_{t+1} - pose_t (rotation: R_{t+1} R_t^T);
  // the last step has no successor and gets zero motion.
  bool absolute = false;
  // Multiplies each unified slot after conversion (e.g. 0.001 for millimetres); gripper ignored.
  std::array<double, kActionDim> scale = {1, 1, 1, 1, 1, 1, 1};
  GripperConvention gripper;

  // Checks the mapping against a source action dimension; the error names what is wrong.
  Status check(int source_dim) const;
  std::array<uint8_t, kActionDim> mask() const;
};

// Maps a T x D source action (row-major) to T x 7 unified actions and the T x 7 mask.
Status map_action(const ActionMapping& m, const std::vector<double>& source, int source_dim, int64_t steps,
                  std::vector<float>* action, std::vector<uint8_t>* mask);

}  // namespace rold::normalize
