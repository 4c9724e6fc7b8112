// The model kinds of model.md and their one spelling: the names in a checkpoint's config, in
// state.json, run.json, metrics and status files, on the wire and on the command line all
// come from model_kind_name and are read back by parse_model_kind. No numeric code here, so
// that the server and the tools can include it alone.
#pragma once

#include <string_view>

#include "rold/shards/status.h"

namespace rold::trainer {

enum class ModelKind {
  kAta,         // "ata": the action autoencoder (DownsampleCVAE)
  kAct,         // "act": the task-aware CVAE alone, decoding from z = 0
  kLpg,         // "lpg": latent diffusion over a frozen ATA (DownsampleObsLDM)
  kLpgRegress,  // "lpg_regress": the same trunk regressing z (non-diffusion LPG)
  kDp,          // "dp": diffusion directly on the action chunk
  kLisa,        // "lisa": the task-aware ATA with a VQ bottleneck and a code predictor (LISA-like)
};

// "ata", "act", "lpg", "lpg_regress", "dp" or "lisa".
const char* model_kind_name(ModelKind kind);
// The kind spelt `name`; invalid_argument listing the known names otherwise.
Result<ModelKind> parse_model_kind(std::string_view name);

// ata and act: a CVAE whose encoder gives a mean and a log-variance (not lisa: its encoder
// gives one vector, quantised; its loss has no KL and it decodes a predicted code).
inline bool is_autoencoder(ModelKind k) {
  return k == ModelKind::kAta || k == ModelKind::kAct;
}
// lpg and lpg_regress: a denoiser trunk over a frozen ATA under `autoencoder.`.
inline bool is_lpg(ModelKind k) {
  return k == ModelKind::kLpg || k == ModelKind::kLpgRegress;
}

// nlohmann::json would silently write an enum as its number: a kind goes into JSON only as
// model_kind_name(kind), and this makes anything else a compile error.
template <class Json>
void to_json(Json&, ModelKind) = delete;

}  // namespace rold::trainer
