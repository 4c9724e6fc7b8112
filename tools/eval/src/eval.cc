#include "rold/eval/eval.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>
#include <string_view>
#include <thread>

#include "rold/ingest/registry.h"
#include "rold/normalize/observation.h"
#include "rold/normalize/sections.h"
#include "rold/shards/episode.h"
#include "rold/shards/reader.h"
#include "rold/sim/robomimic.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/checkpoint_dir.h"
#include "rold/trainer/run.h"

namespace rold::eval {

namespace {

using nlohmann::json;

// The HDF5 keys tools/sim/src/robomimic.cc writes, and what of the Env each comes from.
struct CameraKey {
  const char* key;
  sim::CameraMount mount;
};
constexpr CameraKey kCameraKeys[] = {{"obs/agentview_image", sim::CameraMount::kFront},
                                     {"obs/robot0_eye_in_hand_image", sim::CameraMount::kWrist}};
struct StateKey {
  const char* key;
  const char* low_dim;
  int dims;         // 0: task-dependent
  bool privileged;  // not the robot's own sensing (the paper's protocol excludes it)
};
constexpr StateKey kStateKeys[] = {{"obs/robot0_eef_pos", "ee_pos", 3, false},
                                   {"obs/robot0_eef_quat", "ee_quat", 4, false},
                                   {"obs/robot0_gripper_qpos", "gripper_qpos", 2, false},
                                   {"obs/object", "object", 0, true}};

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

// ---- InputBuilder ------------------------------------------------------------------------

std::string policy_view(const std::string& view, const trainer::ModelConfig& c) {
  // A policy that reads several image tokens was fine-tuned on every view (data.all_views).
  return view.empty() && c.n_img > 1 ? "all" : view;
}

InputBuilder::~InputBuilder() = default;

Result<std::unique_ptr<InputBuilder>> InputBuilder::open(const std::string& shards_root, const std::string& subset,
                                                         const std::string& view, const std::string& registry) {
  ROLD_ASSIGN_OR_RETURN(auto set, shards::ShardSet::open(shards_root));
  const shards::Manifest& m = set->manifest();
  const std::string manifest_path = shards_root + "/manifest.json";
  std::string name = subset;
  if (!m.subsets.count(name) && m.subsets.count("robomimic_" + subset)) name = "robomimic_" + subset;
  auto it = m.subsets.find(name);
  if (it == m.subsets.end()) {
    std::string have;
    for (const auto& [n, info] : m.subsets) have += (have.empty() ? "" : ", ") + n;
    return invalid_argument("subset '" + subset + "' is not in the shard set " + shards_root + " (it has: " + have +
                            ")");
  }
  auto sections = normalize::SubsetSections::from_json(it->second.sections);
  if (!sections.ok()) {
    Status st = sections.status();
    return std::move(st).at_file(manifest_path);
  }
  auto missing = [&](const char* what) {
    return data_error("subset '" + name + "' has no '" + std::string(what) +
                      "' manifest section (not written by rold ingest?)")
        .at_file(manifest_path);
  };
  if (!sections->ingest) return missing(normalize::IngestSection::kName);
  if (!sections->normalization) return missing(normalize::NormalizationSection::kName);
  if (sections->excluded())
    return data_error("subset '" + name + "' is excluded by the ingest: " + sections->filter_report->reason);
  if (it->second.episodes == 0) return data_error("subset '" + name + "' has no episodes");

  std::unique_ptr<InputBuilder> b(new InputBuilder());
  InputSpec& s = b->spec_;
  s.subset = name;
  const normalize::IngestSection& ing = *sections->ingest;
  const normalize::NormalizationSection& ns = *sections->normalization;
  s.normalization = ns.normalization;
  ROLD_ASSIGN_OR_RETURN(normalize::ObservationSettings settings, ing.observation());
  s.image_size = settings.image_size;
  s.image_encoder = settings.image_encoder;
  s.text_encoder = settings.text_encoder;
  if (s.image_encoder == "none")
    return data_error("subset '" + name + "' was ingested without an image encoder: no features to evaluate from");

  // Actions go to Env::step unchanged after invert(): the unified action must be the Env's
  // own layout (robomimic: index 0..6, no scale, relative, +1 close in [-1, 1]).
  if (ns.mapping && !ns.mapping->is_identity())
    return data_error("subset '" + name +
                      "': its action mapping is not the downstream Env's action layout "
                      "(expected index 0..6, scale 1, relative, gripper +1 close in [-1, 1]): " +
                      ns.mapping->to_json().dump());

  // The registry the ingest ran with: view keys and state keys.
  const std::string reg_path = registry.empty() ? ing.registry : registry;
  if (reg_path.empty()) return data_error("subset '" + name + "': the ingest section records no registry; pass one");
  auto reg = ingest::load_registry(reg_path);
  if (!reg.ok())
    return Status(reg.status().code(), "the registry of subset '" + name + "' (" + reg_path +
                                           "): " + reg.status().message() + " (pass --registry)");
  const ingest::SubsetConfig* cfg = reg->find(name);
  if (!cfg) return data_error("subset '" + name + "' is not in the registry " + reg_path);
  std::vector<std::string> names;
  if (view == "all") {  // the sampler's order: the schema's feature keys
    names = shards::feature_views(it->second.schema);
    if (names.empty()) return data_error("subset '" + name + "' stores no view features");
  } else {
    names.push_back(view.empty() ? (ns.canonical_view.empty() ? cfg->canonical_view : ns.canonical_view) : view);
  }
  for (const std::string& vn : names) {
    ViewInput vi;
    vi.name = vn;
    for (const auto& v : cfg->views)
      if (v.name == vn) vi.key = v.key;
    if (vi.key.empty()) {
      std::string have;
      for (const auto& v : cfg->views) have += (have.empty() ? "" : ", ") + v.name;
      return invalid_argument("view '" + vn + "' is not a view of subset '" + name + "' (" + have + ")");
    }
    bool known_camera = false;
    for (const auto& c : kCameraKeys)
      if (vi.key == c.key) vi.camera = c.mount, known_camera = true;
    if (!known_camera)
      return data_error("view '" + vn + "' of subset '" + name + "' reads '" + vi.key +
                        "', which no downstream Env camera writes (obs/agentview_image, obs/robot0_eye_in_hand_image)");
    s.views.push_back(vi);
  }
  for (const auto& key : cfg->state_keys) {
    const StateKey* sk = nullptr;
    for (const auto& k : kStateKeys)
      if (key == k.key) sk = &k;
    if (!sk) return data_error("state key '" + key + "' of subset '" + name + "' is not an Env observation");
    s.state.push_back({sk->low_dim, sk->dims});
    if (sk->privileged) s.privileged_state.push_back(key);
  }
  s.per_episode_instruction = !cfg->instruction_key.empty();

  // The first stored episode: feature and state dims, the instruction and its embedding.
  shards::Episode e;
  ROLD_RETURN_IF_ERROR(set->read_episode(name, 0, &e));
  s.state_dim = e.state_dim;
  if (!cfg->state_keys.empty() && e.state_dim == 0)
    return data_error("subset '" + name + "': the registry declares state keys but the shards store no state");
  for (const ViewInput& vi : s.views) {
    const shards::EpisodeView* ev = nullptr;
    for (const auto& v : e.views)
      if (v.name == vi.name) ev = &v;
    if (!ev) return data_error("view '" + vi.name + "' is not stored in subset '" + name + "'");
    if (ev->feature_dim == 0) return data_error("view '" + vi.name + "' of subset '" + name + "' stores no features");
    if (s.feature_dim != 0 && ev->feature_dim != s.feature_dim)
      return data_error("view '" + vi.name + "' of subset '" + name + "' stores " + std::to_string(ev->feature_dim) +
                        " feature values, view '" + s.views[0].name + "' " + std::to_string(s.feature_dim));
    s.feature_dim = ev->feature_dim;
  }
  s.lang_dim = e.language_embedding_dim;
  if (!e.language_instruction.empty()) s.instruction = e.language_instruction[0];

  // The ingest's own transform: "source" and "none" embeddings are taken as stored.
  if (settings.text_encoder == "none") settings.text_encoder = "source";
  ROLD_ASSIGN_OR_RETURN(b->transform_, normalize::ObservationTransform::create(settings));
  if (b->transform_->feature_dim() != s.feature_dim)
    return data_error("image encoder " + s.image_encoder + " gives " + std::to_string(b->transform_->feature_dim()) +
                      " values, the shards store " + std::to_string(s.feature_dim));
  b->lang_.assign(e.language_embedding.begin(),
                  e.language_embedding.begin() + std::min<size_t>(e.language_embedding.size(), s.lang_dim));
  b->lang_text_ = s.instruction;
  if (b->transform_->text_dim() > 0) {
    if (s.lang_dim > 0) {  // the recomputed embedding must be the stored one
      if (b->transform_->text_dim() != s.lang_dim)
        return data_error("text encoder " + s.text_encoder + " gives " + std::to_string(b->transform_->text_dim()) +
                          " values, the shards store " + std::to_string(s.lang_dim));
      std::vector<float> v(static_cast<size_t>(s.lang_dim));
      ROLD_RETURN_IF_ERROR(b->transform_->instruction(s.instruction, v.data()));
      for (int i = 0; i < s.lang_dim; ++i)
        if (std::abs(v[i] - b->lang_[i]) > 1e-6f)
          return data_error("text encoder " + s.text_encoder + " does not reproduce the stored embedding of '" +
                            s.instruction + "' (subset '" + name + "', dimension " + std::to_string(i) + ")");
    }
  } else if (s.per_episode_instruction) {
    return data_error("subset '" + name + "': per-episode instructions with text encoder '" + s.text_encoder +
                      "' cannot be embedded at evaluation");
  }
  return b;
}

Status InputBuilder::image_feature(const sim::Image& image, float* out) {
  // The ingest's transform on the HDF5 pixels (the Env's RGB bytes, written unchanged, top
  // row first).
  normalize::SourceImage source;
  source.bytes = std::string_view(reinterpret_cast<const char*>(image.rgb.data()), image.rgb.size());
  source.format = "raw";
  source.height = image.height;
  source.width = image.width;
  source.channels = 3;
  ROLD_RETURN_IF_ERROR(transform_->load_image(source));
  return transform_->feature(out);
}

Status InputBuilder::image_features(const std::vector<sim::Image>& images, float* out) {
  if (images.size() != spec_.views.size())
    return internal_error("the Env rendered " + std::to_string(images.size()) + " images for the " +
                          std::to_string(spec_.views.size()) + " views " + spec_.view_names());
  for (size_t v = 0; v < images.size(); ++v)
    ROLD_RETURN_IF_ERROR(image_feature(images[v], out + v * static_cast<size_t>(spec_.feature_dim)));
  return {};
}

std::string InputSpec::view_names() const {
  std::string n;
  for (const auto& v : views) n += (n.empty() ? "" : "+") + v.name;
  return n;
}

Status InputBuilder::state(const sim::Observation& obs, float* out) const {
  std::vector<normalize::StatePart> parts;
  int n_values = 0;
  for (const auto& [key, n] : spec_.state) {
    auto it = obs.low_dim.find(key);
    if (it == obs.low_dim.end())
      return data_error("the Env observation has no '" + key + "' (subset '" + spec_.subset + "')");
    if (n > 0 && static_cast<int>(it->second.size()) != n)
      return data_error("the Env's '" + key + "' has " + std::to_string(it->second.size()) + " values, expected " +
                        std::to_string(n));
    n_values += static_cast<int>(it->second.size());
    if (n_values > spec_.state_dim)
      return data_error("the Env's state keys give more than the " + std::to_string(spec_.state_dim) +
                        " values subset '" + spec_.subset + "' stores");
    parts.push_back({key, it->second});
  }
  if (n_values != spec_.state_dim)
    return data_error("the Env's state keys give " + std::to_string(n_values) + " values, subset '" + spec_.subset +
                      "' stores " + std::to_string(spec_.state_dim));
  return normalize::assemble_state(parts, out);  // as the ingest stores them
}

Status InputBuilder::language(const std::string& env_instruction, float* out) {
  if (spec_.per_episode_instruction && transform_->text_dim() > 0 && env_instruction != lang_text_) {
    lang_.resize(static_cast<size_t>(spec_.lang_dim));
    ROLD_RETURN_IF_ERROR(transform_->instruction(env_instruction, lang_.data()));
    lang_text_ = env_instruction;
  }
  std::copy(lang_.begin(), lang_.end(), out);
  return {};
}

Result<sim::EnvConfig> InputBuilder::env_config(const std::string& task) const {
  ROLD_ASSIGN_OR_RETURN(sim::EnvConfig c, sim::downstream_env_config(task, true));
  std::vector<sim::CameraRequest> keep;
  for (const ViewInput& v : spec_.views) {
    auto cam = std::find_if(c.cameras.begin(), c.cameras.end(), [&](const auto& r) { return r.mount == v.camera; });
    if (cam == c.cameras.end()) return internal_error("downstream Env of '" + task + "' has no camera for view " + v.name);
    keep.push_back(*cam);
  }
  c.cameras = keep;
  return c;
}

// ---- evaluation ---------------------------------------------------------------------------

namespace {

// "ddim-50", "ddpm-1000 clip 1", "ode tol 0.1", "dpm2m-10": what the result was sampled with.
std::string sampler_label(const trainer::SampleOptions& o) {
  if (o.zero_latent) return "none: z = 0 decoded";
  char buf[96];
  switch (o.sampler) {
    case trainer::Sampler::kDdpm: std::snprintf(buf, sizeof buf, "ddpm-1000"); break;
    case trainer::Sampler::kDdim: std::snprintf(buf, sizeof buf, "ddim-%d", o.steps); break;
    case trainer::Sampler::kOde: std::snprintf(buf, sizeof buf, "ode tol %g", o.tol); break;
    case trainer::Sampler::kDpm2m: std::snprintf(buf, sizeof buf, "dpm2m-%d", o.steps); break;
  }
  std::string s = buf;
  const bool clips = o.sampler == trainer::Sampler::kDdpm || o.sampler == trainer::Sampler::kDdim;
  if (clips && o.clip.clip_sample) {
    std::snprintf(buf, sizeof buf, " clip %g", o.clip.clip_range);
    s += buf;
  }
  return s;
}

}  // namespace

json EvalResult::to_json() const {
  json eps = json::array();
  for (const auto& e : per_episode)
    eps.push_back({{"seed", e.seed}, {"success", e.success}, {"steps", e.steps}, {"predictions", e.predictions}});
  return {{"subset", subset},
          {"task", task},
          {"view", view},
          {"model_kind", model_kind},
          {"temporal_ensemble", temporal_ensemble},
          {"sampler", sampler},
          {"max_steps", max_steps},
          {"privileged_state", privileged_state},
          {"protocol", privileged_state.empty() ? "paper" : "privileged state"},
          {"episodes", episodes},
          {"successes", successes},
          {"success_rate", success_rate},
          {"mean_steps", mean_steps},
          {"predictions", predictions},
          {"ms_per_prediction", ms_per_prediction},
          {"seconds", seconds},
          {"per_episode", eps}};
}

void TemporalEnsemble::add(int t, const float* chunk) {
  if (t == 0) chunks_.clear();  // a new episode
  std::erase_if(chunks_, [&](const auto& c) { return t - c.first >= h_; });
  chunks_.push_back({t, std::vector<float>(chunk, chunk + static_cast<size_t>(h_) * a_)});
}

std::vector<float> TemporalEnsemble::action(int t) const {
  std::vector<float> a(static_cast<size_t>(a_), 0.f);
  double wsum = 0;
  int i = 0;
  for (const auto& [t0, c] : chunks_) {
    if (t < t0 || t - t0 >= h_) continue;
    const double w = std::exp(-m_ * i++);
    for (int j = 0; j < a_; ++j) a[j] += static_cast<float>(w * c[static_cast<size_t>(t - t0) * a_ + j]);
    wsum += w;
  }
  if (wsum > 0)
    for (float& v : a) v = static_cast<float>(v / wsum);
  return a;
}

namespace {

Status check_loop_options(const EvalOptions& opt) {
  if (opt.episodes < 1) return invalid_argument("episodes must be >= 1");
  if (opt.execute_steps < 1) return invalid_argument("execute steps must be >= 1");
  if (opt.max_steps < 0) return invalid_argument("max steps must be >= 0");
  if (opt.workers < 1) return invalid_argument("workers must be >= 1");
  return Status::ok_status();
}

// What the workers share: the next episode index to run, and what each episode gave.
struct Episodes {
  std::atomic<int> next{0};
  std::vector<EpisodeOutcome> outcomes;  // [episodes], by index
  std::mutex mu;
  std::vector<double> ms;  // every policy call's wall time
  int max_steps = 0;
};

// One worker: episodes from the shared counter until none is left, each on this worker's
// own Env, inputs and policy. An episode's outcome depends only on its index (the Env's seed
// and the policy's per-step seeds come from it), not on the worker that ran it.
Status run_episodes(const EvalOptions& opt, InputBuilder& inputs, const ChunkPolicy& policy, Episodes& all) {
  ROLD_ASSIGN_OR_RETURN(sim::EnvConfig cfg, inputs.env_config(opt.task));
  cfg.max_steps = opt.max_steps;
  ROLD_ASSIGN_OR_RETURN(auto env, sim::Env::create(cfg));
  const InputSpec& spec = inputs.spec();
  std::vector<float> img(spec.views.size() * static_cast<size_t>(spec.feature_dim)), state(static_cast<size_t>(spec.state_dim)),
      lang(static_cast<size_t>(spec.lang_dim));
  trainer::Inputs<float> in;
  in.B = 1;
  in.img = img.data();
  in.state = spec.state_dim > 0 ? state.data() : nullptr;
  in.lang = spec.lang_dim > 0 ? lang.data() : nullptr;
  std::vector<double> ms;
  for (int i; (i = all.next.fetch_add(1)) < opt.episodes;) {
    EpisodeOutcome ep;
    ep.seed = opt.seed + static_cast<uint64_t>(i);
    ROLD_ASSIGN_OR_RETURN(sim::Observation obs, env->reset(ep.seed));
    ROLD_RETURN_IF_ERROR(inputs.language(env->instruction(), lang.data()));
    while (!env->done() && !env->success()) {
      ROLD_RETURN_IF_ERROR(inputs.image_features(obs.images, img.data()));
      if (spec.state_dim > 0) ROLD_RETURN_IF_ERROR(inputs.state(obs, state.data()));
      const uint64_t pseed =
          sim::derive_seed(opt.sample.seed, "eval", ep.seed * 100003 + static_cast<uint64_t>(env->steps()));
      const auto p0 = std::chrono::steady_clock::now();
      ROLD_ASSIGN_OR_RETURN(std::vector<float> chunk, policy(*env, in, pseed));
      ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - p0).count());
      ++ep.predictions;
      if (chunk.empty() || chunk.size() % 7 != 0)
        return internal_error("the policy returned " + std::to_string(chunk.size()) + " values, not k x 7");
      const int k = std::min<int>(opt.execute_steps, static_cast<int>(chunk.size() / 7));
      for (int j = 0; j < k && !env->done() && !env->success(); ++j)
        ROLD_RETURN_IF_ERROR(env->advance(std::span<const float>(chunk.data() + 7 * j, 7)));
      if (!env->done() && !env->success()) {  // rendered only where the policy looks next
        ROLD_ASSIGN_OR_RETURN(obs, env->observe());
      }
    }
    ep.success = env->success();
    ep.steps = env->steps();
    std::lock_guard<std::mutex> lock(all.mu);
    all.outcomes[static_cast<size_t>(i)] = ep;
    all.max_steps = env->max_steps();
  }
  std::lock_guard<std::mutex> lock(all.mu);
  all.ms.insert(all.ms.end(), ms.begin(), ms.end());
  return Status::ok_status();
}

// The workers' loops on threads (one worker: this thread), the first error if any.
Status run_workers(const EvalOptions& opt, const std::vector<std::function<Status(Episodes&)>>& workers,
                   Episodes& all) {
  all.outcomes.assign(static_cast<size_t>(opt.episodes), {});
  if (workers.size() == 1) return workers[0](all);
  std::vector<Status> st(workers.size());
  std::vector<std::thread> threads;
  for (size_t w = 0; w < workers.size(); ++w)
    threads.emplace_back([&, w] {
      st[w] = workers[w](all);
      if (!st[w].ok()) all.next = opt.episodes;  // the others stop after their current episode
    });
  for (auto& t : threads) t.join();
  for (const auto& s : st) ROLD_RETURN_IF_ERROR(s);
  return Status::ok_status();
}

EvalResult summarize(const EvalOptions& opt, const InputSpec& spec, Episodes& all, double seconds) {
  EvalResult r;
  r.subset = spec.subset;
  r.task = opt.task;
  r.view = spec.view_names();
  r.privileged_state = spec.privileged_state;
  r.max_steps = all.max_steps;
  r.per_episode = std::move(all.outcomes);
  for (const auto& ep : r.per_episode) {
    r.successes += ep.success ? 1 : 0;
    r.mean_steps += ep.steps;
    r.predictions += ep.predictions;
  }
  r.seconds = seconds;
  r.episodes = opt.episodes;
  r.success_rate = static_cast<double>(r.successes) / r.episodes;
  r.mean_steps /= r.episodes;
  r.ms_per_prediction = median(all.ms);
  return r;
}

}  // namespace

Result<EvalResult> evaluate_with(const EvalOptions& opt, InputBuilder& inputs, const ChunkPolicy& policy) {
  ROLD_RETURN_IF_ERROR(check_loop_options(opt));
  Episodes all;
  const auto t0 = std::chrono::steady_clock::now();
  ROLD_RETURN_IF_ERROR(run_workers(opt, {[&](Episodes& e) { return run_episodes(opt, inputs, policy, e); }}, all));
  return summarize(opt, inputs.spec(), all,
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}

namespace {

// One worker of evaluate_policy: its own inputs, model copy, predictor and ensembler (none of
// them is thread-safe).
struct PolicyWorker {
  std::unique_ptr<InputBuilder> inputs;
  std::unique_ptr<trainer::Model<float>> model;
  std::unique_ptr<trainer::Policy> predictor;
  std::unique_ptr<TemporalEnsemble> ensembler;
  std::vector<float> zero_lang, chunk;
  ChunkPolicy policy;
};

}  // namespace

Result<EvalResult> evaluate_policy(const EvalOptions& opt) {
  ROLD_RETURN_IF_ERROR(check_loop_options(opt));
  ROLD_RETURN_IF_ERROR(sim::downstream_env_config(opt.task, false).status());  // unknown task: before any I/O
  ROLD_ASSIGN_OR_RETURN(std::string model_path, trainer::resolve_model_path(opt.checkpoint));
  ROLD_ASSIGN_OR_RETURN(auto model, trainer::load_model(model_path));
  const trainer::ModelConfig mc = model->config();
  if (opt.sample.zero_latent && mc.kind != trainer::ModelKind::kLpg)
    return invalid_argument(std::string("zero_latent: a ") + trainer::model_kind_name(mc.kind) +
                            " policy does not sample a latent (lpg policies do)");
  const std::string view = policy_view(opt.view, mc);
  ROLD_ASSIGN_OR_RETURN(auto inputs, InputBuilder::open(opt.shards, opt.subset, view, opt.registry));
  const InputSpec spec = inputs->spec();
  if (!spec.privileged_state.empty() && mc.S > 0 && !opt.allow_privileged_state) {
    std::string keys;
    for (const auto& k : spec.privileged_state) keys += (keys.empty() ? "" : ", ") + k;
    return invalid_argument("checkpoint " + opt.checkpoint + " was trained on subset '" + spec.subset +
                            "', whose low-dim state includes privileged state (" + keys +
                            "): the evaluation protocol allows proprioception only; fine-tune on a subset "
                            "without it, or allow privileged state explicitly (the result then says so)");
  }
  auto mismatch = [&](const std::string& what) {
    return invalid_argument("checkpoint " + opt.checkpoint + " does not fit subset '" + spec.subset + "': " + what);
  };
  if (mc.A != 7) return mismatch("A = " + std::to_string(mc.A) + ", the Env takes 7-D actions");
  if (mc.reads_observation()) {
    if (mc.n_img != static_cast<int>(spec.views.size()))
      return mismatch("n_img = " + std::to_string(mc.n_img) + ", evaluation feeds " +
                      std::to_string(spec.views.size()) + " image feature(s) (" + spec.view_names() + ")");
    if (mc.F != spec.feature_dim)
      return mismatch("F = " + std::to_string(mc.F) + ", view '" + spec.view_names() + "' features have " +
                      std::to_string(spec.feature_dim) + " values");
    if (mc.S > 0 && mc.S != spec.state_dim)
      return mismatch("S = " + std::to_string(mc.S) + ", the subset's state has " + std::to_string(spec.state_dim) +
                      " values");
  }
  if (spec.lang_dim > 0 && mc.T != spec.lang_dim)
    return mismatch("T = " + std::to_string(mc.T) + ", the instruction embedding has " + std::to_string(spec.lang_dim) +
                    " values");
  const bool ensemble = opt.ensemble == EvalOptions::Ensemble::kOn ||
                        (opt.ensemble == EvalOptions::Ensemble::kAuto && mc.kind == trainer::ModelKind::kAct);
  const int n_workers = std::min(opt.workers, opt.episodes);
  std::vector<PolicyWorker> pw(static_cast<size_t>(n_workers));
  for (int w = 0; w < n_workers; ++w) {
    PolicyWorker& p = pw[static_cast<size_t>(w)];
    if (w == 0) {
      p.inputs = std::move(inputs);
      p.model = std::move(model);
    } else {
      ROLD_ASSIGN_OR_RETURN(p.inputs, InputBuilder::open(opt.shards, opt.subset, view, opt.registry));
      ROLD_ASSIGN_OR_RETURN(p.model, trainer::load_model(model_path));
    }
    p.predictor = std::make_unique<trainer::Policy>(*p.model);
    p.ensembler = std::make_unique<TemporalEnsemble>(mc.h, mc.A, opt.ensemble_m);
    p.chunk.resize(static_cast<size_t>(mc.h) * mc.A);
    p.policy = [&opt, &spec, &mc, ensemble, &p](sim::Env& env, const trainer::Inputs<float>& in,
                                                uint64_t pseed) -> Result<std::vector<float>> {
      trainer::Inputs<float> x = in;
      if (mc.S == 0) x.state = nullptr;  // trained without the low-dim state
      if (!x.lang) {                     // no embedding in the shards: the sampler feeds zeros
        p.zero_lang.assign(static_cast<size_t>(mc.T), 0.f);
        x.lang = p.zero_lang.data();
      }
      trainer::SampleOptions so = opt.sample;
      so.seed = pseed;
      ROLD_RETURN_IF_ERROR(p.predictor->predict(x, so, p.chunk.data()).status());
      spec.normalization.invert(p.chunk.data(), mc.h);
      if (!ensemble) return p.chunk;
      p.ensembler->add(env.steps(), p.chunk.data());
      return p.ensembler->action(env.steps());  // one action: the next call is at the next step
    };
  }
  std::vector<std::function<Status(Episodes&)>> workers;
  for (auto& p : pw)
    workers.push_back([&opt, &p](Episodes& e) { return run_episodes(opt, *p.inputs, p.policy, e); });
  Episodes all;
  const auto t0 = std::chrono::steady_clock::now();
  ROLD_RETURN_IF_ERROR(run_workers(opt, workers, all));
  EvalResult r =
      summarize(opt, spec, all, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  r.model_kind = trainer::model_kind_name(mc.kind);
  r.temporal_ensemble = ensemble;
  if (mc.kind == trainer::ModelKind::kLpg || mc.kind == trainer::ModelKind::kDp)
    r.sampler = sampler_label(opt.sample);
  if (mc.S == 0) r.privileged_state.clear();  // the policy never read the state
  return r;
}

}  // namespace rold::eval
