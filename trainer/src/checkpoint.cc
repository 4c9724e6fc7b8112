#include "rold/trainer/checkpoint.h"

#include <algorithm>
#include <cstring>
#include <set>

#include <nlohmann/json.hpp>

#include "rold/shards/safetensors.h"

namespace rold::trainer {

namespace {
std::string shape_str(const std::vector<int64_t>& s) {
  std::string r = "[";
  for (size_t i = 0; i < s.size(); ++i) r += (i ? ", " : "") + std::to_string(s[i]);
  return r + "]";
}

std::string_view bytes_of(const float* p, size_t n) {
  return std::string_view(reinterpret_cast<const char*>(p), n * sizeof(float));
}

// Checks that file holds exactly the tensors `expected` (prefix + store name) as F32 with the
// store's shapes; lists every problem.
Status check_tensors(const shards::SafetensorsFile& file, const ParamStore<float>& ps, const std::vector<std::string>& prefixes,
                     bool trainable_only, const std::string& path) {
  std::vector<std::string> problems;
  std::set<std::string> expected;
  for (const auto& e : ps.entries()) {
    if (trainable_only && !e.trainable) continue;
    for (const auto& pfx : prefixes) {
      const std::string name = pfx + e.name;
      expected.insert(name);
      const shards::TensorInfo* t = file.find(name);
      if (!t) {
        problems.push_back("missing tensor '" + name + "' " + shape_str(e.shape));
        continue;
      }
      if (t->dtype != "F32") problems.push_back("tensor '" + name + "' has dtype " + t->dtype + ", expected F32");
      if (t->shape != e.shape)
        problems.push_back("tensor '" + name + "' has shape " + shape_str(t->shape) + ", expected " +
                           shape_str(e.shape));
    }
  }
  for (const auto& t : file.tensors())
    if (!expected.count(t.name)) problems.push_back("unexpected tensor '" + t.name + "' " + shape_str(t.shape));
  if (problems.empty()) return Status();
  std::string msg = std::to_string(problems.size()) + " tensor mismatch(es):";
  for (const auto& p : problems) msg += "\n  " + p;
  return data_error(msg).at_file(path);
}
}  // namespace

Status save_model(const std::string& path, const Model<float>& model) {
  std::vector<shards::TensorRef> refs;
  const auto& ps = model.params();
  for (const auto& e : ps.entries())
    refs.push_back(shards::TensorRef{e.name, "F32", e.shape, bytes_of(ps.values().data() + e.offset, e.size)});
  std::map<std::string, std::string> meta{{"config", model.config().to_json()}, {"format", "pt"}, {"producer", "rold"}};
  return shards::write_safetensors(path, refs, meta);
}

Status load_weights(const shards::SafetensorsFile& file, Model<float>& model) {
  auto& ps = model.params();
  ROLD_RETURN_IF_ERROR(check_tensors(file, ps, {""}, false, ""));
  for (const auto& e : ps.entries()) {
    const std::string_view d = file.data(*file.find(e.name));
    std::memcpy(ps.values().data() + e.offset, d.data(), d.size());
  }
  return Status();
}

Result<ModelConfig> read_model_config(const shards::SafetensorsFile& file, const std::string& path) {
  auto it = file.metadata().find("config");
  if (it == file.metadata().end()) return data_error("no model config in __metadata__ (key 'config')").at_file(path);
  auto cfg = ModelConfig::from_json(it->second);
  if (!cfg.ok()) return Status(cfg.status()).at_file(path).at_key("config");
  return cfg;
}

Result<std::unique_ptr<Model<float>>> load_model(const std::string& path) {
  ROLD_ASSIGN_OR_RETURN(shards::SafetensorsFile file, shards::SafetensorsFile::read(path));
  ROLD_ASSIGN_OR_RETURN(ModelConfig cfg, read_model_config(file, path));
  ROLD_ASSIGN_OR_RETURN(auto model, Model<float>::create(cfg));
  Status st = load_weights(file, *model);
  if (!st.ok()) return std::move(st).at_file(path);
  return model;
}

Status save_optimizer(const std::string& path, const ParamStore<float>& ps, const Adam& adam, const Ema* ema,
                      const float* raw_weights) {
  if (adam.m().size() != ps.num_trainable())
    return invalid_argument("optimizer state does not match the model's trainable size");
  if (ema && ema->shadow().size() != ps.num_trainable())
    return invalid_argument("EMA does not match the model's trainable size");
  std::vector<shards::TensorRef> refs;
  for (const auto& e : ps.entries()) {
    if (!e.trainable) continue;
    refs.push_back(shards::TensorRef{"exp_avg." + e.name, "F32", e.shape, bytes_of(adam.m().data() + e.offset, e.size)});
    refs.push_back(shards::TensorRef{"exp_avg_sq." + e.name, "F32", e.shape, bytes_of(adam.v().data() + e.offset, e.size)});
    if (ema)
      refs.push_back(shards::TensorRef{"ema." + e.name, "F32", e.shape, bytes_of(ema->shadow().data() + e.offset, e.size)});
    if (ema && raw_weights)
      refs.push_back(shards::TensorRef{"weights." + e.name, "F32", e.shape, bytes_of(raw_weights + e.offset, e.size)});
  }
  const auto& o = adam.options();
  nlohmann::json opt = {{"beta1", o.beta1},
                        {"beta2", o.beta2},
                        {"eps", o.eps},
                        {"weight_decay", o.weight_decay},
                        {"decoupled", o.decoupled}};
  std::map<std::string, std::string> meta{
      {"optimizer", "adam"}, {"step", std::to_string(adam.steps())}, {"options", opt.dump()}};
  return shards::write_safetensors(path, refs, meta);
}

Status load_optimizer(const std::string& path, const ParamStore<float>& ps, Adam* adam, Ema* ema,
                      AlignedVector<float>* raw_weights) {
  ROLD_ASSIGN_OR_RETURN(shards::SafetensorsFile file, shards::SafetensorsFile::read(path));
  std::vector<std::string> prefixes{"exp_avg.", "exp_avg_sq."};
  auto file_has = [&](const char* prefix) {
    return std::any_of(file.tensors().begin(), file.tensors().end(),
                       [&](const shards::TensorInfo& t) { return t.name.rfind(prefix, 0) == 0; });
  };
  if (ema || file_has("ema.")) prefixes.push_back("ema.");
  if ((ema && raw_weights) || file_has("weights.")) prefixes.push_back("weights.");
  ROLD_RETURN_IF_ERROR(check_tensors(file, ps, prefixes, true, path));
  const auto& md = file.metadata();
  auto step_it = md.find("step");
  auto opt_it = md.find("options");
  if (step_it == md.end() || opt_it == md.end())
    return data_error("optimizer metadata needs 'step' and 'options'").at_file(path);
  int64_t step = 0;
  try {
    step = std::stoll(step_it->second);
  } catch (...) {
    return data_error("optimizer step is not an integer").at_file(path).at_key("step");
  }
  nlohmann::json j = nlohmann::json::parse(opt_it->second, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("beta1") || !j.contains("beta2") || !j.contains("eps") ||
      !j.contains("weight_decay") || !j.contains("decoupled") || !j["beta1"].is_number() || !j["beta2"].is_number() ||
      !j["eps"].is_number() || !j["weight_decay"].is_number() || !j["decoupled"].is_boolean())
    return data_error("optimizer options are not valid JSON").at_file(path).at_key("options");
  AdamOptions o;
  o.beta1 = j["beta1"].get<double>();
  o.beta2 = j["beta2"].get<double>();
  o.eps = j["eps"].get<double>();
  o.weight_decay = j["weight_decay"].get<double>();
  o.decoupled = j["decoupled"].get<bool>();
  *adam = Adam(ps.num_trainable(), o);
  adam->set_steps(step);
  for (const auto& e : ps.entries()) {
    if (!e.trainable) continue;
    auto m = file.data(*file.find("exp_avg." + e.name));
    auto v = file.data(*file.find("exp_avg_sq." + e.name));
    std::memcpy(adam->m().data() + e.offset, m.data(), m.size());
    std::memcpy(adam->v().data() + e.offset, v.data(), v.size());
  }
  if (ema) {
    ema->shadow().assign(ps.num_trainable(), 0.f);
    for (const auto& e : ps.entries()) {
      if (!e.trainable) continue;
      auto w = file.data(*file.find("ema." + e.name));
      std::memcpy(ema->shadow().data() + e.offset, w.data(), w.size());
    }
  }
  if (ema && raw_weights) {
    raw_weights->assign(ps.num_trainable(), 0.f);
    for (const auto& e : ps.entries()) {
      if (!e.trainable) continue;
      auto w = file.data(*file.find("weights." + e.name));
      std::memcpy(raw_weights->data() + e.offset, w.data(), w.size());
    }
  }
  return Status();
}

}  // namespace rold::trainer
