#include "rold/normalize/observation.h"

#include <cmath>

#include "rold/normalize/encoder.h"
#include "rold/shards/episode.h"

namespace rold::normalize {

// ---- ObservationTransform ------------------------------------------------------------------

ObservationTransform::ObservationTransform(const ObservationSettings& settings) : settings_(settings) {}
ObservationTransform::~ObservationTransform() = default;

Result<std::unique_ptr<ObservationTransform>> ObservationTransform::create(const ObservationSettings& settings) {
  std::unique_ptr<ObservationTransform> t(new ObservationTransform(settings));
  if (settings.image_encoder != "none") {
    ROLD_ASSIGN_OR_RETURN(t->image_encoder_, make_image_encoder(settings.image_encoder));
    t->feature_.resize(static_cast<size_t>(t->image_encoder_->dim()));
  }
  if (settings.text_encoder != "source") {
    ROLD_ASSIGN_OR_RETURN(t->text_encoder_, make_text_encoder(settings.text_encoder));
  }
  return t;
}

int ObservationTransform::feature_dim() const {
  return image_encoder_ ? image_encoder_->dim() : 0;
}
int ObservationTransform::text_dim() const {
  return text_encoder_ ? text_encoder_->dim() : 0;
}
std::string ObservationTransform::image_encoder_name() const {
  return image_encoder_ ? image_encoder_->name() : "none";
}
std::string ObservationTransform::text_encoder_name() const {
  return text_encoder_ ? text_encoder_->name() : "source";
}

Status ObservationTransform::load_image(const SourceImage& image) {
  std::string_view format = image.format;
  std::string sniffed;
  if (format != "raw") {
    sniffed = sniff_image_format(image.bytes);
    if (!sniffed.empty()) format = sniffed;
  }
  // The common JPEG stays in its YCbCr planes; the rest (and every error) takes the pixel path.
  planes_ = format == "jpeg" &&
            crop_resize_jpeg(image.bytes, image.height, image.width, settings_.image_size, &planes_image_);
  if (planes_) return {};
  ROLD_ASSIGN_OR_RETURN(cv::Mat pixels, decode_image(image.bytes, format, image.height, image.width, image.channels));
  pixels_ = center_crop_resize(pixels, settings_.image_size);
  return {};
}

void ObservationTransform::shift(int dx, int dy) {
  if (planes_) pixels_ = to_bgr(planes_image_), planes_ = false;
  pixels_ = shift_image(pixels_, dx, dy);
}

Result<std::string> ObservationTransform::jpeg() const {
  return planes_ ? encode_jpeg(planes_image_, settings_.jpeg_quality) : encode_jpeg(pixels_, settings_.jpeg_quality);
}

Status ObservationTransform::encode_current() {
  if (!image_encoder_) return internal_error("no image encoder (image_encoder: none)");
  return planes_ ? image_encoder_->encode_planes(planes_image_, feature_.data())
                 : image_encoder_->encode(pixels_, feature_.data());
}

Status ObservationTransform::feature(uint16_t* out) {
  ROLD_RETURN_IF_ERROR(encode_current());
  to_half(feature_.data(), feature_.size(), out);
  return {};
}

Status ObservationTransform::feature(float* out) {
  ROLD_RETURN_IF_ERROR(encode_current());
  for (size_t i = 0; i < feature_.size(); ++i) out[i] = shards::half_to_float(shards::float_to_half(feature_[i]));
  return {};
}

Status ObservationTransform::instruction(std::string_view text, float* out) {
  if (!text_encoder_) return internal_error("no text encoder (text_encoder: source)");
  auto it = text_cache_.find(text);
  if (it == text_cache_.end()) {
    std::vector<float> vec(static_cast<size_t>(text_encoder_->dim()));
    ROLD_RETURN_IF_ERROR(text_encoder_->encode(text, vec.data()));
    if (text_cache_.size() > 4096) text_cache_.clear();
    it = text_cache_.emplace(std::string(text), std::move(vec)).first;
  }
  std::copy(it->second.begin(), it->second.end(), out);
  return {};
}

// ---- state ------------------------------------------------------------------------------------

Status assemble_state(std::span<const StatePart> parts, float* out) {
  for (const StatePart& p : parts)
    for (double x : p.values) {
      if (!std::isfinite(x))
        return data_error("non-finite state value " + std::to_string(x)).at_key(std::string(p.key));
      *out++ = static_cast<float>(x);
    }
  return {};
}

// ---- action checks --------------------------------------------------------------------------

std::string find_action_jump(const float* action, const uint8_t* mask, int64_t steps, double max_position_jump,
                             double max_rotation_jump) {
  static const char* kSlot[6] = {"dx", "dy", "dz", "droll", "dpitch", "dyaw"};
  for (int d = 0; d < 6; ++d) {
    const double limit = d < 3 ? max_position_jump : max_rotation_jump;
    if (limit <= 0 || !mask[d]) continue;
    for (int64_t t = 0; t + 1 < steps; ++t) {
      const double jump = std::abs(action[(t + 1) * kActionDim + d] - action[t * kActionDim + d]);
      if (jump > limit)
        return std::string(kSlot[d]) + " jumps by " + std::to_string(jump) + " at step " + std::to_string(t + 1) +
               " (limit " + std::to_string(limit) + ")";
    }
  }
  return "";
}

GripperCheck check_gripper(const GripperConvention& g, const double* raw, int64_t steps, double max_violation_share) {
  GripperCheck c;
  c.violations = static_cast<uint64_t>(gripper_violations(g, raw, steps));
  c.values = static_cast<uint64_t>(steps);
  const double share = static_cast<double>(c.violations) / static_cast<double>(steps);
  if (share > max_violation_share)
    c.failure = std::to_string(c.violations) + " of " + std::to_string(steps) + " gripper values break the " +
                gripper_kind_name(g.kind) + " convention (range [" + std::to_string(g.low) + ", " +
                std::to_string(g.high) + "])";
  return c;
}

}  // namespace rold::normalize
