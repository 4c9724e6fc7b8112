// What one step of a source episode becomes: each camera image center-cropped and resized
// (INTER_AREA) to a square, re-encoded as JPEG and run through the frozen image encoder
// (features stored as float16); the proprioceptive state, the registry's state keys
// concatenated in order, as float; the instruction through the frozen text encoder. The
// ingest stores steps with it, `rold eval` turns simulator observations into model inputs
// with it, and the server will do the same for a client's raw observation: one chain, so
// that what a policy sees when it acts is what it was trained on, bit for bit.
// Also the checks of a source episode's unified actions that the ingest applies (erratic
// jumps, gripper convention).
// An ObservationTransform holds encoders, which are not thread-safe: one per thread.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "rold/normalize/action.h"
#include "rold/normalize/image.h"
#include "rold/shards/status.h"

namespace rold::normalize {

class ImageEncoder;
class TextEncoder;

// ---- the settings (the manifest's ingest section records them) ---------------------------

struct ObservationSettings {
  int image_size = 224;                   // side of the stored square
  int jpeg_quality = 90;                  // of the stored JPEG
  bool keep_jpeg = true;                  // store the cropped JPEG (false: features only)
  std::string image_encoder = "builtin";  // a make_image_encoder spec, or "none"
  std::string text_encoder = "hashed";    // a make_text_encoder spec, or "source" (the data's own)
};

// ---- one step's images and instruction ------------------------------------------------------

// One camera image as the source holds it.
struct SourceImage {
  std::string_view bytes;                   // encoded (JPEG, PNG) or raw height x width x channels pixels, RGB
  std::string_view format;                  // "jpeg", "png", "" (by its bytes) or "raw"; encoded bytes are sniffed
  int height = 0, width = 0, channels = 3;  // the declared shape (0 = any for encoded images)
};

class ObservationTransform {
 public:
  // Builds the encoders the settings name; errors name the spec.
  static Result<std::unique_ptr<ObservationTransform>> create(const ObservationSettings& settings);
  ~ObservationTransform();

  const ObservationSettings& settings() const { return settings_; }
  int feature_dim() const;  // values per image feature; 0 without an image encoder
  int text_dim() const;     // values per instruction embedding; 0 for "source"
  // The names the manifest records ("builtin-cnn:seed=...", "hashed-ngrams:dim=768", "none",
  // "source"); image_encoder_spec / text_encoder_spec turn them back into settings.
  std::string image_encoder_name() const;
  std::string text_encoder_name() const;

  // Decodes one camera image and center-crops and resizes it into the transform's current
  // image: YCbCr 4:2:0 JPEGs in their own planes (crop_resize_jpeg), everything else as
  // pixels. An image that cannot be decoded is a data error saying why.
  Status load_image(const SourceImage& image);
  // Moves the current image by (dx, dy) pixels, its border replicated (shift_image): the
  // training-time augmentation of a stored image, then encoded by feature().
  void shift(int dx, int dy);
  // The current image as the stored JPEG (settings().jpeg_quality).
  Result<std::string> jpeg() const;
  // The frozen feature of the current image: feature_dim() float16 values, as the shards
  // store them; or the same values widened to float, as the model sees them.
  Status feature(uint16_t* out);
  Status feature(float* out);

  // The instruction's embedding (text_dim() values); the last few thousand are cached.
  Status instruction(std::string_view text, float* out);

 private:
  explicit ObservationTransform(const ObservationSettings& settings);
  Status encode_current();

  ObservationSettings settings_;
  std::unique_ptr<ImageEncoder> image_encoder_;
  std::unique_ptr<TextEncoder> text_encoder_;
  bool planes_ = false;  // the current image is in planes_image_ (else in pixels_)
  YCbCr420 planes_image_;
  cv::Mat pixels_;
  std::vector<float> feature_;
  std::map<std::string, std::vector<float>, std::less<>> text_cache_;
};

// ---- one step's state ---------------------------------------------------------------------------

// One part of a step's state: the values of one state key at that step.
struct StatePart {
  std::string_view key;  // for errors: the source key (or the Env's name for it)
  std::span<const double> values;
};
// One step's state: the parts (the registry's state keys, in order) concatenated into out
// as float, each double rounded once. A non-finite value is a data error naming its part's
// key.
Status assemble_state(std::span<const StatePart> parts, float* out);

// ---- checks of a source episode's unified actions ---------------------------------------------

// The first implausible step-to-step jump of a real dimension of T x 7 unified actions:
// |a_{t+1} - a_t| beyond max_position_jump (dx, dy, dz) or max_rotation_jump (droll,
// dpitch, dyaw; a limit <= 0 is off), as "dy jumps by 0.5 at step 3 (limit 0.1)"; "" if none.
std::string find_action_jump(const float* action, const uint8_t* mask, int64_t steps, double max_position_jump,
                             double max_rotation_jump);

// The gripper signal of a source action against its declared convention.
struct GripperCheck {
  uint64_t values = 0, violations = 0;  // raw values seen, and those breaking the convention
  std::string failure;                  // set when violations / values exceeds the allowed share
};
GripperCheck check_gripper(const GripperConvention& g, const double* raw, int64_t steps, double max_violation_share);

}  // namespace rold::normalize
