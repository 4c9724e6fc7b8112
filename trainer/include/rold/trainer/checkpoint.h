// Model and optimizer checkpoints as safetensors. The model file holds every parameter and
// buffer under its PyTorch state_dict name (F32) and the model config as JSON under
// __metadata__["config"]; the optimizer file holds Adam's moments per parameter
// ("exp_avg.<name>", "exp_avg_sq.<name>"), the EMA of the weights when there is one
// ("ema.<name>") together with the raw trainable weights it follows ("weights.<name>": a
// training run's model file then holds the EMA, docs/training.md), and the step count and
// options in metadata.
#pragma once

#include <memory>
#include <string>

#include "rold/shards/status.h"
#include "rold/trainer/models.h"
#include "rold/trainer/optim.h"

namespace rold::shards {
class SafetensorsFile;  // rold/shards/safetensors.h
}

namespace rold::trainer {

Status save_model(const std::string& path, const Model<float>& model);
// Copies a parsed file's tensors into model; every missing, unexpected, wrongly shaped or
// wrongly typed tensor is listed in one data_error Status (nothing is copied on error).
Status load_weights(const shards::SafetensorsFile& file, Model<float>& model);
// The config in a model file's __metadata__["config"]; errors name path and the key.
Result<ModelConfig> read_model_config(const shards::SafetensorsFile& file, const std::string& path);
// Rebuilds the model from __metadata__["config"], then loads its weights.
Result<std::unique_ptr<Model<float>>> load_model(const std::string& path);

// With ema, raw_weights (ps's trainable size) is stored next to it when given.
Status save_optimizer(const std::string& path, const ParamStore<float>& ps, const Adam& adam, const Ema* ema = nullptr,
                      const float* raw_weights = nullptr);
// adam is resized to ps's trainable size; names and shapes must match ps. When ema is given,
// the file must hold the EMA too; when raw_weights is given, the raw weights too (resized).
Status load_optimizer(const std::string& path, const ParamStore<float>& ps, Adam* adam, Ema* ema = nullptr,
                      AlignedVector<float>* raw_weights = nullptr);

}  // namespace rold::trainer
