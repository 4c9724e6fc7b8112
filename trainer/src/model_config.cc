// ModelConfig (models.h): the presets, the checks and the JSON stored under a checkpoint's
// __metadata__["config"]. Apart from the networks, so that the configuration readers (and
// their fuzz targets) do not need them.
#include <cmath>
#include <string>

#include <nlohmann/json.hpp>

#include "rold/trainer/models.h"

namespace rold::trainer {

std::string ModelConfig::to_json() const {
  nlohmann::json j = {{"kind", model_kind_name(kind)},
                      {"preset", preset},
                      {"d", d},
                      {"heads", heads},
                      {"enc_layers", enc_layers},
                      {"cond_layers", cond_layers},
                      {"dec_layers", dec_layers},
                      {"den_layers", den_layers},
                      {"dz", dz},
                      {"h", h},
                      {"A", A},
                      {"F", F},
                      {"T", T},
                      {"S", S},
                      {"n_img", n_img},
                      {"task_aware", task_aware},
                      {"obs_agnostic", obs_agnostic},
                      {"dropout", dropout},
                      {"kl_weight", kl_weight}};
  if (kind == ModelKind::kLisa) {
    j["codebook"] = codebook;
    j["commitment"] = commitment;
    j["code_weight"] = code_weight;
  }
  if (latent_scale != 1.0) j["latent_scale"] = latent_scale;
  if (prediction != Prediction::kEpsilon && diffuses())
    j["prediction"] = kPredictionNames[static_cast<int>(prediction)];
  return j.dump();
}

Result<ModelConfig> ModelConfig::from_json(const std::string& text) {
  nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) return data_error("model config is not a JSON object");
  ModelConfig c;
  auto get_int = [&](const char* k, int& v) -> Status {
    if (!j.contains(k)) return Status();
    if (!j[k].is_number_integer()) return data_error(std::string("config '") + k + "' is not an integer");
    v = j[k].get<int>();
    return Status();
  };
  auto get_bool = [&](const char* k, bool& v) -> Status {
    if (!j.contains(k)) return Status();
    if (!j[k].is_boolean()) return data_error(std::string("config '") + k + "' is not a boolean");
    v = j[k].get<bool>();
    return Status();
  };
  auto get_num = [&](const char* k, double& v) -> Status {
    if (!j.contains(k)) return Status();
    if (!j[k].is_number()) return data_error(std::string("config '") + k + "' is not a number");
    v = j[k].get<double>();
    return Status();
  };
  auto get_str = [&](const char* k, std::string& v) -> Status {
    if (!j.contains(k)) return Status();
    if (!j[k].is_string()) return data_error(std::string("config '") + k + "' is not a string");
    v = j[k].get<std::string>();
    return Status();
  };
  std::string kind = model_kind_name(c.kind);
  ROLD_RETURN_IF_ERROR(get_str("kind", kind));
  ROLD_RETURN_IF_ERROR(get_str("preset", c.preset));
  for (auto [k, p] : std::initializer_list<std::pair<const char*, int*>>{{"d", &c.d},
                                                                         {"heads", &c.heads},
                                                                         {"enc_layers", &c.enc_layers},
                                                                         {"cond_layers", &c.cond_layers},
                                                                         {"dec_layers", &c.dec_layers},
                                                                         {"den_layers", &c.den_layers},
                                                                         {"dz", &c.dz},
                                                                         {"h", &c.h},
                                                                         {"A", &c.A},
                                                                         {"F", &c.F},
                                                                         {"T", &c.T},
                                                                         {"S", &c.S},
                                                                         {"n_img", &c.n_img},
                                                                         {"codebook", &c.codebook}})
    ROLD_RETURN_IF_ERROR(get_int(k, *p));
  ROLD_RETURN_IF_ERROR(get_bool("task_aware", c.task_aware));
  ROLD_RETURN_IF_ERROR(get_bool("obs_agnostic", c.obs_agnostic));
  ROLD_RETURN_IF_ERROR(get_num("dropout", c.dropout));
  ROLD_RETURN_IF_ERROR(get_num("kl_weight", c.kl_weight));
  ROLD_RETURN_IF_ERROR(get_num("commitment", c.commitment));
  ROLD_RETURN_IF_ERROR(get_num("code_weight", c.code_weight));
  ROLD_RETURN_IF_ERROR(get_num("latent_scale", c.latent_scale));
  std::string prediction = kPredictionNames[0];
  ROLD_RETURN_IF_ERROR(get_str("prediction", prediction));
  auto pr = parse_prediction(prediction);
  if (!pr.ok()) return data_error("config 'prediction': " + pr.status().message());
  c.prediction = pr.value();
  ROLD_ASSIGN_OR_RETURN(c.kind, parse_model_kind(kind));
  ROLD_RETURN_IF_ERROR(c.validate());
  return c;
}

Status ModelConfig::validate() const {
  if (d <= 0 || heads <= 0 || d % heads != 0) return invalid_argument("d must be a positive multiple of heads");
  if (d % 2 != 0 || d < 4) return invalid_argument("d must be even and >= 4");
  if (F <= 0 || F % 4 != 0) return invalid_argument("F must be a positive multiple of 4");
  if (dz <= 0 || h <= 0 || A <= 0 || T <= 0 || S < 0 || n_img < 0)
    return invalid_argument("dz, h, A, T must be positive; S, n_img non-negative");
  if (enc_layers < 1 || cond_layers < 1 || dec_layers < 1 || den_layers < 1)
    return invalid_argument("layer counts must be >= 1");
  if (dropout < 0 || dropout >= 1) return invalid_argument("dropout must be in [0, 1)");
  if (kind == ModelKind::kAct && !task_aware) return invalid_argument("act is a task-aware CVAE");
  if (kind == ModelKind::kLisa && !task_aware) return invalid_argument("lisa is a task-aware model");
  if (codebook < 1) return invalid_argument("codebook (the number of codes) must be >= 1");
  if (!(commitment >= 0) || !(code_weight >= 0)) return invalid_argument("commitment and code_weight must be >= 0");
  if (!(latent_scale > 0) || !std::isfinite(latent_scale))
    return invalid_argument("latent_scale must be a positive finite number");
  return Status();
}

Result<ModelConfig> ModelConfig::preset_config(const std::string& preset, ModelKind kind) {
  ModelConfig c;
  c.kind = kind;
  c.preset = preset;
  if (preset == "paper") {
    c.d = 512;
    c.heads = 8;
  } else if (preset == "small") {
    c.d = 256;
    c.heads = 8;
  } else if (preset == "tiny") {
    c.d = 128;
    c.heads = 4;
  } else {
    return invalid_argument("unknown preset '" + preset + "' (paper, small, tiny)");
  }
  if (kind == ModelKind::kAct || kind == ModelKind::kLisa) c.task_aware = true;
  ROLD_RETURN_IF_ERROR(c.validate());
  return c;
}

}  // namespace rold::trainer
