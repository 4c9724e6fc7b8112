// The training daemon (run.h): the phase loop, validation, metrics, status, checkpoints
// (written and checked through checkpoint_dir.h), pruning and resume.
#include "rold/trainer/run.h"

#include <algorithm>
#include <chrono>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <optional>
#include <set>

#include "rold/shards/clock.h"
#include "rold/shards/comm.h"
#include "rold/shards/dir_lock.h"
#include "rold/shards/file_io.h"
#include "rold/shards/hash.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/checkpoint_dir.h"
#include "rold/shards/safetensors.h"

namespace rold::trainer {
namespace fs = std::filesystem;
using nlohmann::json;

// ---- checkpoint state ------------------------------------------------------------------------
namespace {

Result<uint64_t> parse_hex64(const json& j) {
  if (!j.is_string() || j.get<std::string>().size() != 16) return data_error("expected 16 hex digits");
  char* end = nullptr;
  const std::string s = j.get<std::string>();
  uint64_t v = std::strtoull(s.c_str(), &end, 16);
  if (*end) return data_error("expected 16 hex digits, got '" + s + "'");
  return v;
}

json rng_to_json(const Rng& r) {
  Rng::State s = r.state();
  uint64_t spare;
  std::memcpy(&spare, &s.spare, 8);
  return {{"s", {shards::hex64(s.s[0]), shards::hex64(s.s[1]), shards::hex64(s.s[2]), shards::hex64(s.s[3])}},
          {"has_spare", s.has_spare},
          {"spare", shards::hex64(spare)}};
}

Status rng_from_json(const json& j, Rng* r) {
  if (!j.is_object() || !j.contains("s") || !j["s"].is_array() || j["s"].size() != 4 || !j.contains("has_spare") ||
      !j.contains("spare"))
    return data_error("rng: expected {s: [4 hex], has_spare, spare}");
  Rng::State s{};
  for (int i = 0; i < 4; ++i) {
    ROLD_ASSIGN_OR_RETURN(s.s[i], parse_hex64(j["s"][i]));
  }
  ROLD_ASSIGN_OR_RETURN(uint64_t spare, parse_hex64(j["spare"]));
  std::memcpy(&s.spare, &spare, 8);
  s.has_spare = j["has_spare"].get<bool>();
  r->set_state(s);
  return Status();
}

// ---- the run --------------------------------------------------------------------------------

// Copies every tensor of a model file whose name (not starting with `skip_prefix`) and shape
// exist in ps; returns the names of ps entries that got nothing (new parameters).
Result<std::vector<std::string>> load_matching(const std::string& path, Model<float>& model,
                                               const std::string& skip_prefix) {
  ROLD_ASSIGN_OR_RETURN(auto file, shards::SafetensorsFile::read(path));
  ParamStore<float>& ps = model.params();
  // A denoiser trained for another target has the same shapes and would be read as this one.
  if (model.config().diffuses()) {
    ROLD_ASSIGN_OR_RETURN(ModelConfig init, read_model_config(file, path));
    if (init.prediction != model.config().prediction)
      return data_error(path + " predicts " + kPredictionNames[int(init.prediction)] + ", and this run's model." +
                        "prediction is " + kPredictionNames[int(model.config().prediction)]);
  }
  std::vector<std::string> fresh;
  for (const auto& e : ps.entries()) {
    if (!skip_prefix.empty() && e.name.rfind(skip_prefix, 0) == 0) continue;
    const shards::TensorInfo* t = file.find(e.name);
    if (!t || t->dtype != "F32" || t->shape != e.shape) {
      fresh.push_back(e.name);
      continue;
    }
    std::string_view d = file.data(*t);
    std::memcpy(ps.values().data() + e.offset, d.data(), e.size * sizeof(float));
  }
  return fresh;
}

// Fine-tuning adds the low-dim state token; any other parameter the pre-trained file lacks
// means it is not the model this configuration describes.
Status only_state_token_is_new(const std::string& path, const std::vector<std::string>& fresh) {
  std::string bad;
  for (const auto& n : fresh)
    if (n.rfind("low_dim_emb.", 0) != 0) bad += "\n  " + n;
  if (bad.empty()) return Status();
  return data_error(path +
                    " does not fit the fine-tuned model (preset or model settings differ); missing or "
                    "differently shaped:" +
                    bad);
}

// A phase's model: the run's model section on its preset, with the data's dimensions.
Result<ModelConfig> model_config_for(const RunConfig& cfg, const WindowSampler& sampler, ModelKind kind) {
  ROLD_ASSIGN_OR_RETURN(ModelConfig base, cfg.model_base(kind));
  json j = json::parse(base.to_json());
  j["h"] = sampler.horizon();
  j["A"] = sampler.action_dim();
  j["F"] = sampler.feature_dim();
  if (sampler.lang_dim() > 0) j["T"] = sampler.lang_dim();
  j["S"] = sampler.state_dim();
  j["n_img"] = sampler.views_per_sample();
  j["kl_weight"] = cfg.kl_weight;
  ROLD_ASSIGN_OR_RETURN(ModelConfig c, ModelConfig::from_json(j.dump()));
  const bool uses_instruction = c.task_aware || is_lpg(kind) || kind == ModelKind::kDp;
  if (uses_instruction && sampler.lang_dim() == 0)
    return data_error(std::string("the ") + model_kind_name(kind) + (c.task_aware ? " (task-aware)" : "") +
                      " model needs instruction embeddings, and no subset of " + shard_roots_text(cfg.data.shards) +
                      " has them");
  ROLD_RETURN_IF_ERROR(c.validate());
  return c;
}

struct Trainer {
  const RunConfig& cfg;
  const RunHooks& hooks;
  std::unique_ptr<WindowSampler> sampler;
  std::vector<Batch> val;
  std::vector<PhaseConfig> phases;
  int64_t phase_offset(size_t p) const {
    int64_t o = 0;
    for (size_t i = 0; i < p; ++i) o += phases[i].steps;
    return o;
  }
  int64_t total_steps() const { return phase_offset(phases.size()); }

  // per phase
  size_t phase = 0;
  std::unique_ptr<Model<float>> model;
  std::unique_ptr<DataParallel> replicas;  // of model, one per thread
  std::unique_ptr<Optimizer> opt;
  Rng rng{1};
  int64_t step = 0;  // global steps done
  double best_val = std::numeric_limits<double>::infinity();
  double last_val = std::numeric_limits<double>::quiet_NaN();
  int64_t last_val_step = -1;
  double last_loss = std::numeric_limits<double>::quiet_NaN();
  std::string last_checkpoint;
  std::FILE* metrics = nullptr;
  std::vector<double> rates;
  RunResult result;
  shards::DirLock lock;  // of cfg.run_dir, from the start of run() until the Trainer is gone

  std::chrono::steady_clock::time_point t_start = std::chrono::steady_clock::now();
  std::chrono::steady_clock::time_point t_ckpt = t_start, t_status = t_start;
  double elapsed_before = 0;  // seconds of earlier sessions of this run

  void log(const std::string& s) const {
    if (hooks.log) hooks.log(s);
  }
  // An MPI job's ranks (hooks.comm): rank 0 alone writes the run directory; every rank
  // trains its rows of every batch (DataParallel) and takes the same decisions.
  shards::Comm* comm() const { return hooks.comm && hooks.comm->size() > 1 ? hooks.comm : nullptr; }
  bool root() const { return !comm() || comm()->is_root(); }
  int ranks() const { return comm() ? comm()->size() : 1; }
  // Rank 0's verdict on every rank: "ok:<text>" or "error:<message>" (one-process: as given).
  Result<std::string> agree_with_root(Status root_status, std::string text) {
    if (!comm()) {
      if (!root_status.ok()) return root_status;
      return text;
    }
    std::string v = root() ? (root_status.ok() ? "ok:" + text : "error:" + root_status.to_string()) : std::string();
    ROLD_RETURN_IF_ERROR(comm()->broadcast(v, 0));
    if (root() && !root_status.ok()) return root_status;
    if (v.rfind("ok:", 0) == 0) return v.substr(3);
    return Status(StatusCode::kCancelled, "rank 0 failed: " + v.substr(6));
  }
  const char* phase_name() const { return model_kind_name(phases[phase].kind); }
  double elapsed() const {
    return elapsed_before + std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  }

  Result<ModelConfig> model_config(ModelKind kind) const { return model_config_for(cfg, *sampler, kind); }

  StepOptions step_options(size_t p) const {
    StepOptions so = cfg.optim;
    so.total = phases[p].steps;
    so.warmup = std::min<int64_t>(so.warmup, phases[p].steps);
    return so;
  }

  // The model from now on, with its replicas (which take its values at every step).
  void adopt(std::unique_ptr<Model<float>> m) {
    replicas.reset();
    model = std::move(m);
    replicas = std::make_unique<DataParallel>(*model, cfg.threads, comm());
  }

  // With EMA, the model's trainable values and the shadow change places: the shadow is what
  // validation, checkpoints' model files and the next phase use; the raw weights keep
  // training. Called in pairs.
  void swap_ema() {
    if (!opt || !opt->has_ema()) return;
    auto& v = model->params().values();
    auto& sh = opt->ema().shadow();
    std::swap_ranges(sh.begin(), sh.end(), v.begin());
  }

  // A fresh model for phase p (from its initialisation), a fresh optimizer.
  Status begin_phase(size_t p, const std::string& previous_phase_model) {
    phase = p;
    const ModelKind kind = phases[p].kind;
    ROLD_ASSIGN_OR_RETURN(ModelConfig mc, model_config(kind));
    ROLD_ASSIGN_OR_RETURN(auto fresh_model, Model<float>::create(mc, cfg.seed * 1000003 + p));
    adopt(std::move(fresh_model));
    auto& ps = model->params();
    auto report_fresh = [&](const std::string& from, const std::vector<std::string>& fresh) {
      std::string s = std::string("phase ") + model_kind_name(kind) + ": initialised from " + from;
      if (!fresh.empty()) {
        s += "; new parameters:";
        for (const auto& n : fresh) s += " " + n;
      }
      log(s);
    };
    // A pre-trained model of this phase's kind, with only the state token new.
    auto init_from = [&](const std::string& init, const std::string& skip_prefix, const std::string& note) -> Status {
      ROLD_ASSIGN_OR_RETURN(std::string path, resolve_model_path(init));
      ROLD_ASSIGN_OR_RETURN(auto fresh, load_matching(path, *model, skip_prefix));
      ROLD_RETURN_IF_ERROR(only_state_token_is_new(path, fresh));
      report_fresh(path + note, fresh);
      return Status();
    };
    const bool from_scratch = cfg.stage == "finetune" && cfg.init_ata == kInitNone;
    if (kind == ModelKind::kAta && cfg.stage == "finetune") {
      if (from_scratch)
        log("phase ata: random initialisation (init.ata none: no pre-training)");
      else
        ROLD_RETURN_IF_ERROR(init_from(cfg.init_ata, "", ""));
    } else if (is_lpg(kind)) {
      const std::string ata_path = cfg.stage == "finetune" ? previous_phase_model : cfg.init_ata;
      ROLD_ASSIGN_OR_RETURN(std::string path, resolve_model_path(ata_path));
      ROLD_ASSIGN_OR_RETURN(auto ata, load_model(path));
      ROLD_RETURN_IF_ERROR(init_lpg_from_ata(*model, *ata));
      if (cfg.stage != "finetune")
        log(std::string("phase ") + model_kind_name(kind) + ": autoencoder (frozen) from " + path);
      else if (from_scratch)
        log(std::string("phase ") + model_kind_name(kind) +
            ": random initialisation (init.lpg none), autoencoder from " + path);
      else
        ROLD_RETURN_IF_ERROR(init_from(cfg.init_lpg, "autoencoder.", " (autoencoder: " + path + ")"));
    } else if (!cfg.init_model.empty()) {  // dp, act, lisa
      ROLD_RETURN_IF_ERROR(init_from(cfg.init_model, "", ""));
    }
    if (kind == ModelKind::kLpg && cfg.scale_latents) ROLD_RETURN_IF_ERROR(scale_latents());
    opt = std::make_unique<Optimizer>(ps, step_options(p));
    rng = Rng(cfg.seed * 7919 + 17 * p + 1);
    best_val = std::numeric_limits<double>::infinity();
    last_val = std::numeric_limits<double>::quiet_NaN();
    last_val_step = -1;
    return Status();
  }

  // train.scale_latents: latent_scale = 1 / the std of the latents the LPG trains on (the
  // frozen ATA's posterior samples z = mean + std * noise, or with lpg_latent: mean the
  // means) of the next kScaleBatches training batches, every value of z together (latent
  // diffusion's scale_by_std). The window stream is put back where it was, so the phase
  // trains on the batches it would have without.
  static constexpr int kScaleBatches = 16;
  Status scale_latents() {
    const SamplerPosition at = sampler->position();
    const int dz = model->config().dz;
    Rng r(cfg.seed * 104729 + 13 * phase + 5);
    std::vector<float> m, lv;
    double sum = 0, sum2 = 0;
    size_t n = 0;
    for (int i = 0; i < kScaleBatches; ++i) {
      ROLD_RETURN_IF_ERROR(sampler->next(cfg.batch, &batch));
      m.resize(size_t(batch.B) * dz);
      lv.resize(m.size());
      model->ata_encode(batch.inputs(), m.data(), lv.data());
      for (size_t k = 0; k < m.size(); ++k) {
        const double noise = r.normal();  // drawn either way: one stream whatever the target
        const double z = cfg.lpg_on_mean ? double(m[k]) : m[k] + std::exp(0.5 * double(lv[k])) * noise;
        sum += z;
        sum2 += z * z;
      }
      n += m.size();
    }
    ROLD_RETURN_IF_ERROR(sampler->seek(at));
    const double mu = sum / double(n), sd = std::sqrt(std::max(0.0, sum2 / double(n) - mu * mu));
    const char* what = cfg.lpg_on_mean ? "posterior means" : "posterior samples";
    if (!(sd > 0) || !std::isfinite(sd))
      return data_error(std::string("train.scale_latents: the ATA's ") + what + " have std " + std::to_string(sd));
    model->set_latent_scale(1.0 / sd);
    replicas.reset();  // the replicas are made from the model's config
    replicas = std::make_unique<DataParallel>(*model, cfg.threads, comm());
    char line[160];
    std::snprintf(line, sizeof line, "phase lpg: latent scale %.5g (1 / the std %.5g of %zu %s)", 1.0 / sd, sd, n,
                  what);
    log(line);
    return Status();
  }

  // Workspace of the steps, reused.
  std::vector<float> noise, z, mean, logvar, tt, eps;
  std::vector<int> codes;  // lisa: the chosen codes of the last batch
  Batch batch;

  // One loss evaluation (train: with backward and dropout) on a batch, its rows split
  // between the replicas; noise from r (drawn here, the same for any thread count).
  Result<DataParallel::Losses> loss_on(const Batch& b, Rng& r, bool training) {
    const Inputs<float> in = b.inputs();
    const ModelConfig& c = model->config();
    if (c.kind == ModelKind::kDp) return dp_loss_on(b, r, training);
    if (c.kind == ModelKind::kLisa) return lisa_loss_on(b, r, training);
    const size_t nz = size_t(b.B) * c.dz;
    noise.resize(nz);
    for (auto& v : noise) v = float(r.normal());
    const bool ata = is_autoencoder(c.kind);
    if (!ata) {
      mean.resize(nz);
      logvar.resize(nz);
      z.resize(nz);
      eps.resize(nz);
      tt.resize(b.B);
      for (int i = 0; i < b.B; ++i) tt[i] = float(std::min<uint64_t>(999, uint64_t(r.uniform() * 1000)));
      for (auto& v : eps) v = float(r.normal());
    }
    return replicas->run(b.B, r, training, [&](Model<float>& m, int b0, int b1, Rng& rr) {
      const Inputs<float> s = slice_rows(in, c, b0, b1);
      const size_t o = size_t(b0) * c.dz;
      DataParallel::Losses l;
      if (ata) {
        l.loss = m.ata_loss(s, noise.data() + o, training, training, &rr, &l.mse, &l.kl);
        return l;
      }
      // z drawn from the frozen ATA's posterior of this slice's chunks (train.lpg_latent: mean,
      // the posterior mean)
      m.ata_encode(s, mean.data() + o, logvar.data() + o);
      for (size_t i = o; i < o + size_t(s.B) * c.dz; ++i)
        z[i] = cfg.lpg_on_mean ? mean[i] : mean[i] + std::exp(0.5f * logvar[i]) * noise[i];
      l.loss = l.mse = m.lpg_loss(s, z.data() + o, tt.data() + b0, eps.data() + o, training, training, &rr);
      return l;
    });
  }

  // lisa: no noise; each replica writes its rows' codes.
  Result<DataParallel::Losses> lisa_loss_on(const Batch& b, Rng& r, bool training) {
    const Inputs<float> in = b.inputs();
    const ModelConfig& c = model->config();
    codes.assign(b.B, 0);
    auto losses = replicas->run(b.B, r, training, [&](Model<float>& m, int b0, int b1, Rng& rr) {
      LisaTerms t;
      t.codes = codes.data() + b0;
      DataParallel::Losses l;
      l.loss = m.lisa_loss(slice_rows(in, c, b0, b1), training, training, &rr, &t);
      l.mse = t.mse;
      l.vq = t.vq;
      l.ce = t.ce;
      l.accuracy = t.accuracy;
      return l;
    });
    if (losses.ok() && comm()) {  // every rank's codes, for the codebook metrics (small integers: exact)
      std::vector<double> all(codes.begin(), codes.end());
      ROLD_RETURN_IF_ERROR(comm()->allreduce_sum(all.data(), all.size()));
      for (int i = 0; i < b.B; ++i) codes[i] = int(all[i]);
    }
    return losses;
  }

  // dp: the noise-prediction loss on the noisy action chunk, t uniform in [0, 1000).
  Result<DataParallel::Losses> dp_loss_on(const Batch& b, Rng& r, bool training) {
    const Inputs<float> in = b.inputs();
    const ModelConfig& c = model->config();
    const size_t per = size_t(c.h) * c.A;
    tt.resize(b.B);
    for (int i = 0; i < b.B; ++i) tt[i] = float(std::min<uint64_t>(999, uint64_t(r.uniform() * 1000)));
    eps.resize(size_t(b.B) * per);
    for (auto& v : eps) v = float(r.normal());
    return replicas->run(b.B, r, training, [&](Model<float>& m, int b0, int b1, Rng& rr) {
      const Inputs<float> s = slice_rows(in, c, b0, b1);
      DataParallel::Losses l;
      l.loss = l.mse = m.dp_loss(s, s.actions, tt.data() + b0, eps.data() + size_t(b0) * per, training, training, &rr);
      return l;
    });
  }

  Result<double> validate() {
    if (val.empty()) return std::numeric_limits<double>::quiet_NaN();
    swap_ema();  // the weights a checkpoint's model file holds
    double sum = 0;
    int n = 0;
    for (size_t i = 0; i < val.size(); ++i) {
      Rng r(0x76616c ^ (cfg.seed * 31 + i));  // the same noise at every validation
      // ATA, act, lisa: the reconstruction error (the other terms depend on their weights); LPG,
      // dp: the noise loss; the non-diffusion LPG: its latent MSE.
      auto l = loss_on(val[i], r, false);
      if (!l.ok()) {
        swap_ema();
        return l.status();
      }
      sum += l->mse * val[i].B;
      n += val[i].B;
    }
    swap_ema();
    return sum / n;
  }

  // The lisa terms and the batch's codebook usage: collapse onto a few codes is VQ's classic
  // failure, seen here as codes_used and perplexity (exp of the codes' entropy) near 1.
  void add_lisa_metrics(const DataParallel::Losses& l, json* m) const {
    (*m)["mse"] = l.mse;
    (*m)["codebook"] = l.vq;    // ||sg[z_e] - e||^2
    (*m)["commitment"] = l.vq;  // ||z_e - sg[e]||^2: the same value, its gradient to the encoder
    (*m)["ce"] = l.ce;
    (*m)["code_accuracy"] = l.accuracy;
    std::vector<int> count(model->config().codebook, 0);
    for (int k : codes) ++count[k];
    int used = 0;
    double entropy = 0;
    for (int n : count)
      if (n > 0) {
        ++used;
        const double p = double(n) / double(codes.size());
        entropy -= p * std::log(p);
      }
    (*m)["codes_used"] = used;
    (*m)["perplexity"] = std::exp(entropy);
  }

  void write_metrics(const json& j) {  // rank 0 alone has the file open
    if (!metrics) return;
    std::string s = j.dump() + "\n";
    std::fwrite(s.data(), 1, s.size(), metrics);
    std::fflush(metrics);
  }

  void write_status(const std::string& state) {
    if (!root()) return;
    const double el = elapsed();
    const int64_t total = total_steps();
    double rate = rates.empty() ? 0 : rates.back();
    double eta = rate > 0 ? double(total - step) * cfg.batch / rate : -1;
    json s = {{"run", cfg.run_dir},
              {"stage", cfg.stage},
              {"phase", phase_name()},
              {"state", state},
              {"step", step},
              {"total_steps", total},
              {"phase_step", step - phase_offset(phase)},
              {"phase_steps", phases[phase].steps},
              {"loss", std::isfinite(last_loss) ? json(last_loss) : json(nullptr)},
              {"val_loss", std::isfinite(last_val) ? json(last_val) : json(nullptr)},
              {"best_val_loss", std::isfinite(best_val) ? json(best_val) : json(nullptr)},
              {"lr", opt ? opt->lr() : 0.0},
              {"samples_per_s", rate},
              {"eta_s", eta},
              {"elapsed_s", el},
              {"last_checkpoint", last_checkpoint},
              {"updated_at", shards::utc_now()}};
    (void)shards::write_file_atomic(cfg.run_dir + "/status.json", s.dump(2) + "\n");
    t_status = std::chrono::steady_clock::now();
  }

  // Rank 0 writes the checkpoint; the other ranks wait for its name (or its failure), so
  // that a following phase or a resume reads a complete checkpoint on every rank.
  Status save_checkpoint(bool phase_done) {
    const bool val_now = last_val_step == step;
    const bool new_best = val_now && std::isfinite(last_val) && last_val <= best_val;
    std::string final_dir;
    Status written = root() ? write_checkpoint(phase_done, val_now, new_best, &final_dir) : Status();
    ROLD_ASSIGN_OR_RETURN(final_dir, agree_with_root(written, final_dir));
    if (new_best) best_val = last_val;
    last_checkpoint = final_dir;
    t_ckpt = std::chrono::steady_clock::now();
    if (!root()) return Status();
    prune();
    log("checkpoint " + final_dir + (val_now ? " (val " + std::to_string(last_val) + ")" : ""));
    if (hooks.on_checkpoint) hooks.on_checkpoint(final_dir);
    return Status();
  }

  Status write_checkpoint(bool phase_done, bool val_now, bool new_best, std::string* final_dir) {
    ROLD_ASSIGN_OR_RETURN(const std::string tmp, begin_checkpoint(cfg.run_dir, step));
    // With EMA the model file holds the averaged weights (what is evaluated, served and
    // fine-tuned from) and the optimizer file the raw ones the run resumes from.
    swap_ema();
    Status saved = save_model(tmp + "/" + kModelFile, *model);
    swap_ema();
    ROLD_RETURN_IF_ERROR(saved);
    ROLD_RETURN_IF_ERROR(save_optimizer(tmp + "/" + kOptimizerFile, model->params(), opt->adam(),
                                        opt->has_ema() ? &opt->ema() : nullptr, model->params().values().data()));
    json st = {{"step", step},
               {"stage", cfg.stage},
               {"phase", phase_name()},
               {"phase_index", phase},
               {"phase_step", step - phase_offset(phase)},
               {"phase_done", phase_done},
               {"model_kind", model_kind_name(model->config().kind)},
               {"val_loss", val_now && std::isfinite(last_val) ? json(last_val) : json(nullptr)},
               {"best_val_loss", std::isfinite(best_val) ? json(best_val) : json(nullptr)},
               {"train_loss", std::isfinite(last_loss) ? json(last_loss) : json(nullptr)},
               {"rng", rng_to_json(rng)},
               {"sampler", sampler->position().to_json()},
               {"samples_seen", step * cfg.batch},
               {"ranks", ranks()},
               {"elapsed_s", elapsed()},
               {"created_at", shards::utc_now()},
               {"fingerprint", cfg.fingerprint()}};
    ROLD_RETURN_IF_ERROR(write_checkpoint_state(tmp, std::move(st), {kModelFile, kOptimizerFile}));
    ROLD_ASSIGN_OR_RETURN(*final_dir, commit_checkpoint(cfg.run_dir, step));
    const std::string name = checkpoint_name(step);
    if (new_best) ROLD_RETURN_IF_ERROR(write_pointer(cfg.run_dir, best_pointer_name(phases[phase].kind), name));
    ROLD_RETURN_IF_ERROR(write_pointer(cfg.run_dir, kLatestPointer, name));
    return Status();
  }

  // Keeps the last K, the best of each phase and the end of each finished phase.
  void prune() {
    auto dirs = list_step_dirs(cfg.run_dir);
    std::set<std::string> keep;
    for (size_t i = dirs.size() > size_t(cfg.keep) ? dirs.size() - cfg.keep : 0; i < dirs.size(); ++i)
      keep.insert(dirs[i].second);
    for (const auto& p : phases) {
      std::string b = read_pointer(cfg.run_dir + "/" + best_pointer_name(p.kind));
      if (!b.empty()) keep.insert(cfg.run_dir + "/" + b);
    }
    for (const auto& [s, d] : dirs) {
      if (keep.count(d)) continue;
      auto t = shards::read_file(d + "/" + kStateFile);
      json st = t.ok() ? json::parse(t.value(), nullptr, false) : json();
      if (st.is_object() && st.value("phase_done", false)) continue;
      // Out of sight first (a .tmp- name: removed at every start, entered by no reader), so
      // that a crash during the removal leaves no half checkpoint under a step-* name.
      std::error_code ec;
      const std::string gone = cfg.run_dir + "/.tmp-pruned-" + fs::path(d).filename().string();
      fs::rename(d, gone, ec);
      fs::remove_all(ec ? d : gone, ec);
    }
  }

  // Restores everything from a checkpoint; returns false when it ends a phase that has a
  // successor (the caller starts that phase from it).
  Status restore(const CheckpointInfo& info) {
    const json& st = info.state;
    if (st.value("fingerprint", json()) != cfg.fingerprint()) {
      return invalid_argument(
          "the run directory " + cfg.run_dir + " holds a run with another configuration (" + info.dir +
          "); choose a new run directory, or restore the configuration it was started with:\n  then: " +
          st.value("fingerprint", json()).dump() + "\n  now:  " + cfg.fingerprint().dump());
    }
    phase = st.value("phase_index", 0);
    if (phase >= phases.size()) return data_error(info.dir + "/" + kStateFile + ": phase_index out of range");
    step = info.step;
    ROLD_ASSIGN_OR_RETURN(auto loaded, load_model(info.dir + "/" + kModelFile));
    adopt(std::move(loaded));
    opt = std::make_unique<Optimizer>(model->params(), step_options(phase));
    AlignedVector<float> raw;
    ROLD_RETURN_IF_ERROR(load_optimizer(info.dir + "/" + kOptimizerFile, model->params(), &opt->adam(),
                                        opt->has_ema() ? &opt->ema() : nullptr, &raw));
    if (opt->has_ema())  // the model file held the average: the raw weights go on training
      std::copy(raw.begin(), raw.end(), model->params().values().begin());
    ROLD_RETURN_IF_ERROR(rng_from_json(st.value("rng", json()), &rng).at_file(info.dir + "/" + kStateFile));
    ROLD_ASSIGN_OR_RETURN(auto pos, SamplerPosition::from_json(st.value("sampler", json())));
    ROLD_RETURN_IF_ERROR(sampler->seek(pos));
    auto number = [&](const char* k, double otherwise) {
      return st.contains(k) && st[k].is_number() ? st[k].get<double>() : otherwise;
    };
    const double nan = std::numeric_limits<double>::quiet_NaN();
    best_val = number("best_val_loss", std::numeric_limits<double>::infinity());
    last_val = number("val_loss", nan);
    last_val_step = std::isfinite(last_val) ? step : -1;
    last_loss = number("train_loss", nan);
    elapsed_before = st.value("elapsed_s", 0.0);
    last_checkpoint = info.dir;
    return Status();
  }

  // metrics.jsonl keeps only the lines up to the checkpoint's step (a resumed run rewrites
  // what followed, identically).
  Status open_metrics(int64_t upto) {
    const std::string p = cfg.run_dir + "/metrics.jsonl";
    std::string kept;
    if (upto >= 0) {
      std::ifstream in(p);
      std::string line;
      while (std::getline(in, line)) {
        json j = json::parse(line, nullptr, false);
        if (j.is_object() && j.value("step", int64_t(-1)) <= upto) kept += line + "\n";
      }
    }
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(p, kept));
    metrics = std::fopen(p.c_str(), "ab");
    if (!metrics) return io_error("cannot open " + p);
    return Status();
  }

  // Rank 0 resolves the checkpoint to continue from and the other ranks restore that one:
  // "dir:<checkpoint>", "none" (a fresh run) or an error.
  Result<std::optional<CheckpointInfo>> resolve_start() {
    std::optional<CheckpointInfo> info;
    Status failed;
    std::string verdict = "none";
    if (root()) {
      std::vector<std::string> messages;
      auto found = find_checkpoint(cfg.run_dir, &messages);
      for (const auto& m : messages) log(m);
      result.messages = messages;
      if (found.ok()) {
        info = found.value();
        verdict = "dir:" + info->dir;
      } else if (found.status().code() != StatusCode::kNotFound) {
        failed = found.status();
      } else if (!messages.empty()) {
        // Checkpoints exist but none passes its checks: starting over would overwrite them.
        std::string m = cfg.run_dir + " holds checkpoints, and none is usable:";
        for (const auto& x : messages) m += "\n  " + x;
        failed = data_error(m + "\nmove them away or choose another run directory");
      }
    }
    ROLD_ASSIGN_OR_RETURN(verdict, agree_with_root(failed, verdict));
    if (!root() && verdict.rfind("dir:", 0) == 0) {
      ROLD_ASSIGN_OR_RETURN(CheckpointInfo c, check_checkpoint(verdict.substr(4)));
      info = std::move(c);
    }
    return info;
  }

  Result<RunResult> run() {
    phases = cfg.phases();
    if (root()) {
      std::error_code ec;
      fs::create_directories(cfg.run_dir, ec);
      if (ec) return io_error("cannot create " + cfg.run_dir + ": " + ec.message());
      // One writer per run directory: before anything in it is removed, renamed or written.
      ROLD_ASSIGN_OR_RETURN(lock, shards::DirLock::acquire(cfg.run_dir, "rold train"));
      if (!lock.takeover_message().empty()) log(lock.takeover_message());
      remove_unfinished_checkpoints(cfg.run_dir);
    }
    if (cfg.batch < ranks())
      return invalid_argument("train.batch " + std::to_string(cfg.batch) + " is smaller than the " +
                              std::to_string(ranks()) + " ranks of the job: every rank needs a row of every batch");
    if (comm())
      log(std::to_string(ranks()) + " ranks x " + std::to_string(cfg.threads) + " threads: every rank trains " +
          std::to_string(cfg.batch / ranks()) + "-" + std::to_string((cfg.batch + ranks() - 1) / ranks()) +
          " rows of every batch of " + std::to_string(cfg.batch) + "; rank 0 writes the run directory");
    set_compute_threads(1);  // the threads run data-parallel replicas (DataParallel)
    ROLD_ASSIGN_OR_RETURN(sampler, WindowSampler::open(cfg.data));
    ROLD_ASSIGN_OR_RETURN(val, sampler->validation(cfg.batch, cfg.val_windows));
    ROLD_ASSIGN_OR_RETURN(std::optional<CheckpointInfo> found, resolve_start());
    int64_t resumed_at = -1;
    if (found) {
      ROLD_RETURN_IF_ERROR(restore(*found));
      result.resumed = true;
      result.resumed_from = found->dir;
      resumed_at = step;
      log("resuming from " + found->dir + " (step " + std::to_string(step) + ", phase " + phase_name() + ")");
      const int then = found->state.value("ranks", 1);
      if (then != ranks())
        log("the checkpoint was written by a job of " + std::to_string(then) + " ranks, this one has " +
            std::to_string(ranks()) + ": the losses from here on equal the uninterrupted run's to float rounding only");
      if (found->state.value("phase_done", false)) {
        if (phase + 1 >= phases.size()) {
          log("the run is already complete");
          result.finished = true;
        } else {
          ROLD_RETURN_IF_ERROR(begin_phase(phase + 1, found->dir));
        }
      }
    } else {
      ROLD_RETURN_IF_ERROR(begin_phase(0, ""));
    }
    if (root()) {
      // Written only now: a refused resume must leave the existing run's files as they were.
      json desc = {{"config", cfg.to_json()}, {"data", sampler->describe()}, {"phases", json::array()}};
      desc["ranks"] = ranks();
      for (const auto& p : phases) desc["phases"].push_back({{"kind", model_kind_name(p.kind)}, {"steps", p.steps}});
      ROLD_RETURN_IF_ERROR(shards::write_file_atomic(cfg.run_dir + "/run.json", desc.dump(2) + "\n"));
      ROLD_RETURN_IF_ERROR(open_metrics(resumed_at));
    }
    if (!result.finished) ROLD_RETURN_IF_ERROR(loop());
    if (metrics) std::fclose(metrics);
    metrics = nullptr;
    result.step = step;
    result.last_checkpoint = last_checkpoint;
    result.best_val_loss = best_val;
    result.last_val_loss = last_val;
    result.last_train_loss = last_loss;
    result.seconds = elapsed();
    if (!rates.empty()) {
      std::vector<double> r = rates;
      std::nth_element(r.begin(), r.begin() + r.size() / 2, r.end());
      result.samples_per_s = r[r.size() / 2];
    }
    write_status(result.finished ? "finished" : "stopped");
    return result;
  }

  // The decisions every rank must take together, agreed once per step (one allreduce of an
  // int, max): a stop request (SIGTERM on any rank) and rank 0's clock saying a timed
  // checkpoint is due. Without ranks: this process's own.
  static constexpr int kAgreeCheckpoint = 1, kAgreeStop = 2;
  Result<int> agree(bool timed_checkpoint_due) {
    int mine = (hooks.stop && hooks.stop->load()) ? kAgreeStop : 0;
    if (root() && timed_checkpoint_due) mine |= kAgreeCheckpoint;
    if (!comm()) return mine;
    return comm()->allreduce_max(mine);  // a stop (2 or 3) outranks a timed checkpoint (1)
  }

  Status loop() {
    auto t_log = std::chrono::steady_clock::now();
    int64_t steps_since_log = 0;
    int flags = -1;  // agree()'d at the end of the last step; -1: not yet
    for (;;) {
      const int64_t phase_end = phase_offset(phase + 1);
      while (step < phase_end) {
        if (flags < 0) {
          ROLD_ASSIGN_OR_RETURN(flags, agree(false));
        }
        if (flags >= kAgreeStop) {
          log("stop requested at step " + std::to_string(step) + ": writing a checkpoint");
          result.stop_requested = true;
          ROLD_RETURN_IF_ERROR(save_checkpoint(false));
          return Status();
        }
        ROLD_RETURN_IF_ERROR(sampler->next(cfg.batch, &batch));
        model->params().zero_grad();
        const double lr = opt->lr();
        ROLD_ASSIGN_OR_RETURN(const DataParallel::Losses l, loss_on(batch, rng, true));
        last_loss = l.loss;
        const double gnorm = opt->step(model->params());
        if (!std::isfinite(last_loss))
          return data_error("the loss became " + std::to_string(last_loss) + " at step " + std::to_string(step + 1) +
                            " (phase " + phase_name() + "); the last checkpoint is " + last_checkpoint);
        ++step;
        ++steps_since_log;
        if (step % cfg.log_every == 0) {
          auto now = std::chrono::steady_clock::now();
          double dt = std::chrono::duration<double>(now - t_log).count();
          if (dt > 0) rates.push_back(double(steps_since_log) * cfg.batch / dt);
          t_log = now;
          steps_since_log = 0;
          json m = {{"step", step}, {"phase", phase_name()}, {"loss", last_loss}, {"lr", lr}, {"grad_norm", gnorm}};
          if (is_autoencoder(phases[phase].kind)) {
            m["mse"] = l.mse;
            m["kl"] = l.kl;
          }
          if (phases[phase].kind == ModelKind::kLisa) add_lisa_metrics(l, &m);
          write_metrics(m);
        }
        const bool end = step == phase_end;
        if (step % cfg.validate_every == 0 || end) {
          ROLD_ASSIGN_OR_RETURN(last_val, validate());
          last_val_step = step;
          if (std::isfinite(last_val)) write_metrics({{"step", step}, {"phase", phase_name()}, {"val_loss", last_val}});
          log("step " + std::to_string(step) + "/" + std::to_string(total_steps()) + " " + phase_name() + " loss " +
              std::to_string(last_loss) + " val " + std::to_string(last_val) +
              (rates.empty() ? "" : " (" + std::to_string(int(rates.back())) + " samples/s)"));
        }
        const double since_ckpt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_ckpt).count();
        ROLD_ASSIGN_OR_RETURN(flags, agree(since_ckpt > cfg.checkpoint_minutes * 60));
        const bool timed = flags == kAgreeCheckpoint;
        const bool stop_here = cfg.stop_after >= 0 && step >= cfg.stop_after;
        if (end || step % cfg.checkpoint_every == 0 || timed || stop_here)
          ROLD_RETURN_IF_ERROR(save_checkpoint(end));
        if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t_status).count() >= cfg.status_seconds)
          write_status("running");
        if (stop_here && !end) {
          log("stop_after " + std::to_string(cfg.stop_after) + " reached");
          return Status();
        }
        if (stop_here && end && phase + 1 < phases.size()) return Status();
      }
      if (phase + 1 >= phases.size()) {
        result.finished = true;
        return Status();
      }
      ROLD_RETURN_IF_ERROR(begin_phase(phase + 1, last_checkpoint));
    }
  }
};

}  // namespace

Result<ModelConfig> final_model_config(const RunConfig& cfg) {
  ROLD_RETURN_IF_ERROR(cfg.validate());
  ROLD_ASSIGN_OR_RETURN(auto sampler, WindowSampler::open(cfg.data));
  return model_config_for(cfg, *sampler, cfg.phases().back().kind);
}

int64_t parameter_count(const ModelConfig& c) {
  auto m = Model<float>::create(c);
  return m.ok() ? int64_t(m.value()->params().values().size()) : -1;
}

Result<RunResult> run_training(const RunConfig& cfg, const RunHooks& hooks) {
  ROLD_RETURN_IF_ERROR(cfg.validate());
  std::error_code ec;
  const bool existed = fs::exists(cfg.run_dir, ec);
  Result<RunResult> r = [&] {
    Trainer t{cfg, hooks};
    return t.run();
  }();  // the Trainer, and with it the lock file, gone
  // A run refused before it wrote anything (a bad init checkpoint, data that does not open)
  // leaves no directory behind: remove() takes an empty directory only.
  if (!r.ok() && !existed) fs::remove(cfg.run_dir, ec);
  return r;
}

}  // namespace rold::trainer
