// `rold encoder train`: frames in memory, batches from one seeded generator, Adam, and the run
// directory <output>.run/ with state.safetensors (every parameter, Adam's moments and step,
// the data generator's state, the recent losses, and the options it was made with), written
// atomically every checkpoint_every steps.
//
// The output's metadata: format "rold-image-encoder", version "1", architecture
// (kEncoderArchName), input_size, c1, c2, keypoints, grid, output_dim, objective, steps,
// batch, lr, seed, shards (the root), shards_manifest_crc32c, subsets, view, frames, loss.
// Its tensors: conv1.w [c1, 75], conv1.b, conv2.w [c2, 9 c1], conv2.b, conv3.w [K, 9 c2],
// conv3.b, ssm.alpha [1], F32 (encoder_net.h's layout).
#include "rold/trainer/encoder_train.h"

#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <map>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "encoder_net.h"
#include "rold/normalize/encoder.h"
#include "rold/normalize/image.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/dir_lock.h"
#include "rold/shards/file_io.h"
#include "rold/shards/hash.h"
#include "rold/shards/reader.h"
#include "rold/shards/safetensors.h"
#include "rold/trainer/optim.h"

namespace rold::trainer {
namespace fs = std::filesystem;
using nlohmann::json;

const char* encoder_objective_name(EncoderObjective o) {
  return o == EncoderObjective::kTcn ? "tcn" : "autoencoder";
}

Result<EncoderObjective> parse_encoder_objective(const std::string& name) {
  if (name == "tcn") return EncoderObjective::kTcn;
  if (name == "autoencoder") return EncoderObjective::kAutoencoder;
  return invalid_argument("unknown encoder objective '" + name + "' (expected tcn or autoencoder)");
}

namespace {

constexpr int64_t kWarmup = 50;
constexpr size_t kLossWindow = 20;

// Every frame of the chosen views, resized, as RGB bytes; one clip per (episode, view).
struct Frames {
  int S = 0;
  std::vector<uint8_t> pixels;
  struct Clip {
    int64_t first = 0;
    int steps = 0;
    int text = -1;  // into texts
  };
  std::vector<Clip> clips;
  int text_dim = 0;
  std::vector<float> texts;  // [distinct instructions, text_dim]
  std::vector<std::string> subsets;
  uint32_t manifest_crc = 0;
  int64_t count() const { return S ? static_cast<int64_t>(pixels.size() / (size_t(S) * S * 3)) : 0; }
};

Result<Frames> load_frames(const EncoderTrainOptions& o) {
  Frames f;
  f.S = o.arch.input;
  ROLD_ASSIGN_OR_RETURN(std::shared_ptr<shards::ShardSet> set, shards::ShardSet::open(o.shards));
  ROLD_ASSIGN_OR_RETURN(std::string manifest_text, shards::read_file(set->path_of(shards::kManifestName)));
  f.manifest_crc = shards::crc32c(manifest_text);
  std::vector<std::string> subsets = o.subsets;
  if (subsets.empty())
    for (const auto& [name, info] : set->manifest().subsets)
      if (info.episodes > 0) subsets.push_back(name);
  for (const auto& s : subsets) {
    auto it = set->manifest().subsets.find(s);
    if (it == set->manifest().subsets.end())
      return not_found("subset '" + s + "' is not in the shard set").at_file(set->path_of(shards::kManifestName));
    if (it->second.episodes == 0) return data_error("subset '" + s + "' has no episodes").at_file(o.shards);
  }
  f.subsets = subsets;
  ROLD_ASSIGN_OR_RETURN(auto stream, shards::EpisodeStream::open(set, subsets));
  std::map<std::string, int> text_ids;
  bool text_everywhere = true;
  shards::Episode e;
  const size_t frame_bytes = size_t(f.S) * f.S * 3;
  while (true) {
    ROLD_ASSIGN_OR_RETURN(bool more, stream->next(&e));
    if (!more) break;
    const auto& pos = stream->position();
    int text = -1;
    if (e.language_embedding_dim > 0 && !e.language_instruction.empty()) {
      if (f.text_dim == 0) f.text_dim = e.language_embedding_dim;
      if (e.language_embedding_dim != f.text_dim)
        return data_error("instruction embeddings of " + std::to_string(e.language_embedding_dim) +
                          " values, earlier episodes had " + std::to_string(f.text_dim))
            .at_file(pos.file)
            .at_key(std::string(shards::keys::kLanguageEmbedding));
      auto [it, fresh] = text_ids.emplace(e.language_instruction[0], static_cast<int>(text_ids.size()));
      if (fresh) f.texts.insert(f.texts.end(), e.language_embedding.begin(), e.language_embedding.begin() + f.text_dim);
      text = it->second;
    } else {
      text_everywhere = false;
    }
    const int stride = o.max_frames_per_episode > 0
                           ? static_cast<int>((e.num_steps + o.max_frames_per_episode - 1) / o.max_frames_per_episode)
                           : 1;
    bool matched = false;
    for (const auto& v : e.views) {
      if (o.view != "all" && v.name != o.view) continue;
      matched = true;
      if (v.jpeg.empty())
        return data_error("view '" + v.name + "' of subset '" + e.subset + "' keeps no JPEG (ingest with keep_jpeg)")
            .at_file(pos.file)
            .at_key(shards::keys::view_jpeg(v.name));
      std::vector<int> steps;
      for (int t = 0; t < static_cast<int>(v.jpeg.size()); t += stride) steps.push_back(t);
      Frames::Clip c{f.count(), static_cast<int>(steps.size()), text};
      f.pixels.resize(f.pixels.size() + steps.size() * frame_bytes);
      std::vector<Status> errors(steps.size());
      const int threads = std::max(1, std::min<int>(o.threads, static_cast<int>(steps.size())));
      auto work = [&](int w) {
        for (size_t i = w; i < steps.size(); i += threads) {
          auto img = normalize::decode_image(v.jpeg[steps[i]], "jpeg");
          if (!img.ok()) {
            errors[i] = img.status();
            continue;
          }
          normalize::trained_encoder_pixels(*img, f.S, f.pixels.data() + (c.first + i) * frame_bytes);
        }
      };
      std::vector<std::thread> pool;
      for (int w = 1; w < threads; ++w) pool.emplace_back(work, w);
      work(0);
      for (auto& t : pool) t.join();
      for (size_t i = 0; i < steps.size(); ++i)
        if (!errors[i].ok())
          return std::move(errors[i])
              .at_file(pos.file)
              .at_key(shards::keys::view_jpeg(v.name) + " step " + std::to_string(steps[i]));
      f.clips.push_back(c);
    }
    if (!matched && o.view != "all")
      return not_found("subset '" + e.subset + "' has no view '" + o.view + "'").at_file(pos.file);
  }
  if (f.clips.empty()) return data_error("no frames to train on").at_file(o.shards);
  if (!text_everywhere) {  // the alignment term needs every episode's instruction
    f.text_dim = 0;
    f.texts.clear();
    for (auto& c : f.clips) c.text = -1;
  }
  return f;
}

// The batch of one step, drawn from rng.
void sample_batch(const Frames& f, EncoderObjective objective, int batch, Rng& rng,
                  EncoderModel<float>::Batch* b) {
  const size_t frame = size_t(f.S) * f.S * 3;
  const uint64_t clips = f.clips.size();
  std::vector<int64_t> picks;
  if (objective == EncoderObjective::kAutoencoder) {
    for (int i = 0; i < batch; ++i) {
      const auto& c = f.clips[rng.next_u64() % clips];
      picks.push_back(c.first + static_cast<int64_t>(rng.next_u64() % uint64_t(c.steps)));
    }
  } else {
    const int P = std::max(1, batch / 3);
    std::vector<int64_t> anchors(P), pos(P), far(P);
    b->text.assign(size_t(P) * f.text_dim, 0.f);
    b->text_group.assign(P, -1);
    for (int i = 0; i < P; ++i) {
      const uint64_t ci = rng.next_u64() % clips;
      const auto& c = f.clips[ci];
      const int t = static_cast<int>(rng.next_u64() % uint64_t(c.steps));
      int d = 1 + static_cast<int>(rng.next_u64() % 3);
      if (rng.next_u64() & 1) d = -d;
      int tp = std::min(std::max(t + d, 0), c.steps - 1);
      if (tp == t && c.steps > 1) tp = t + 1 < c.steps ? t + 1 : t - 1;
      const int gap = std::max(8, c.steps / 4);
      int64_t tf = -1;
      for (int tries = 0; tries < 8 && tf < 0 && c.steps > gap; ++tries) {
        const int cand = static_cast<int>(rng.next_u64() % uint64_t(c.steps));
        if (std::abs(cand - t) >= gap) tf = c.first + cand;
      }
      if (tf < 0) {  // a frame of another clip
        uint64_t cj = rng.next_u64() % clips;
        if (cj == ci && clips > 1) cj = (cj + 1) % clips;
        const auto& o = f.clips[cj];
        tf = o.first + static_cast<int64_t>(rng.next_u64() % uint64_t(o.steps));
      }
      anchors[i] = c.first + t;
      pos[i] = c.first + tp;
      far[i] = tf;
      if (f.text_dim > 0) {
        std::copy_n(f.texts.data() + size_t(c.text) * f.text_dim, f.text_dim, b->text.data() + size_t(i) * f.text_dim);
        b->text_group[i] = c.text;
      }
    }
    picks = anchors;
    picks.insert(picks.end(), pos.begin(), pos.end());
    picks.insert(picks.end(), far.begin(), far.end());
  }
  b->n = static_cast<int>(picks.size());
  b->images.resize(picks.size() * frame);
  for (size_t i = 0; i < picks.size(); ++i) {
    const uint8_t* p = f.pixels.data() + size_t(picks[i]) * frame;
    float* out = b->images.data() + i * frame;
    for (size_t j = 0; j < frame; ++j) out[j] = normalize::trained_encoder_input_value(p[j]);
  }
}

// What a resumed run must share with the run that wrote the checkpoint.
std::string options_fingerprint(const EncoderTrainOptions& o) {
  std::error_code ec;
  json j = {{"shards", fs::absolute(o.shards, ec).lexically_normal().string()},
            {"subsets", o.subsets},
            {"view", o.view},
            {"architecture", kEncoderArchName},
            {"input_size", o.arch.input},
            {"c1", o.arch.c1},
            {"c2", o.arch.c2},
            {"keypoints", o.arch.keypoints},
            {"grid", o.arch.grid},
            {"objective", encoder_objective_name(o.objective)},
            {"steps", o.steps},
            {"batch", o.batch},
            {"lr", o.lr},
            {"seed", o.seed},
            {"threads", o.threads},
            {"max_frames_per_episode", o.max_frames_per_episode}};
  return j.dump();
}

std::string_view bytes_of(const AlignedVector<float>& v) {
  return {reinterpret_cast<const char*>(v.data()), v.size() * sizeof(float)};
}

std::string hex_bits(double x) {
  uint64_t u;
  std::memcpy(&u, &x, 8);
  return shards::hex64(u);
}
double from_hex_bits(const std::string& s) {
  uint64_t u = std::stoull(s, nullptr, 16);
  double x;
  std::memcpy(&x, &u, 8);
  return x;
}

struct Checkpoint {
  int64_t step = 0;
  std::vector<double> losses;
};

Status save_state(const std::string& path, const std::string& fingerprint, EncoderModel<float>& model,
                  const Adam& adam, const Rng& rng, const Checkpoint& c) {
  const auto& ps = model.params();
  const int64_t n = static_cast<int64_t>(ps.values().size());
  const Rng::State st = rng.state();
  json r = {shards::hex64(st.s[0]), shards::hex64(st.s[1]), shards::hex64(st.s[2]), shards::hex64(st.s[3]),
            st.has_spare, hex_bits(st.spare)};
  json losses = json::array();
  for (double l : c.losses) losses.push_back(hex_bits(l));
  std::map<std::string, std::string> meta = {{"options", fingerprint},
                                             {"step", std::to_string(c.step)},
                                             {"adam_steps", std::to_string(adam.steps())},
                                             {"rng", r.dump()},
                                             {"losses", losses.dump()}};
  return shards::write_safetensors(path,
                                   {{"params", "F32", {n}, bytes_of(ps.values())},
                                    {"adam.m", "F32", {n}, bytes_of(adam.m())},
                                    {"adam.v", "F32", {n}, bytes_of(adam.v())}},
                                   meta);
}

Status load_state(const std::string& path, const std::string& fingerprint, EncoderModel<float>& model, Adam& adam,
                  Rng& rng, Checkpoint* c) {
  ROLD_ASSIGN_OR_RETURN(shards::SafetensorsFile f, shards::SafetensorsFile::read(path));
  auto meta = [&](const std::string& k) -> Result<std::string> {
    auto it = f.metadata().find(k);
    if (it == f.metadata().end()) return data_error("encoder training state lacks metadata").at_file(path).at_key(k);
    return it->second;
  };
  ROLD_ASSIGN_OR_RETURN(std::string recorded, meta("options"));
  if (recorded != fingerprint)
    return invalid_argument("the run directory was made with other options (recorded " + recorded + ", now " +
                            fingerprint + "): use the same flags, or another --output")
        .at_file(path);
  auto& ps = model.params();
  for (auto [name, dst] : {std::pair{"params", &ps.values()}, std::pair{"adam.m", &adam.m()},
                           std::pair{"adam.v", &adam.v()}}) {
    const shards::TensorInfo* t = f.find(name);
    if (!t || t->dtype != "F32" || t->shape != std::vector<int64_t>{static_cast<int64_t>(dst->size())})
      return data_error("encoder training state: missing or misshapen tensor").at_file(path).at_key(name);
    std::memcpy(dst->data(), f.data(*t).data(), dst->size() * sizeof(float));
  }
  try {
    ROLD_ASSIGN_OR_RETURN(std::string step, meta("step"));
    ROLD_ASSIGN_OR_RETURN(std::string adam_steps, meta("adam_steps"));
    ROLD_ASSIGN_OR_RETURN(std::string r, meta("rng"));
    ROLD_ASSIGN_OR_RETURN(std::string losses, meta("losses"));
    c->step = std::stoll(step);
    adam.set_steps(std::stoll(adam_steps));
    json jr = json::parse(r);
    Rng::State st{};
    for (int i = 0; i < 4; ++i) st.s[i] = std::stoull(jr.at(i).get<std::string>(), nullptr, 16);
    st.has_spare = jr.at(4).get<bool>();
    st.spare = from_hex_bits(jr.at(5).get<std::string>());
    rng.set_state(st);
    c->losses.clear();
    for (const auto& l : json::parse(losses)) c->losses.push_back(from_hex_bits(l.get<std::string>()));
  } catch (const std::exception& e) {
    return data_error(std::string("encoder training state: bad metadata: ") + e.what()).at_file(path);
  }
  return {};
}

Status write_encoder(const std::string& path, const EncoderTrainOptions& o, const Frames& f,
                     const EncoderModel<float>& model, double loss) {
  std::error_code ec;
  std::string subsets;
  for (const auto& s : f.subsets) subsets += (subsets.empty() ? "" : ",") + s;
  char lr[32], l[32], crc[9];
  std::snprintf(lr, sizeof lr, "%.17g", o.lr);
  std::snprintf(l, sizeof l, "%.9g", loss);
  std::snprintf(crc, sizeof crc, "%08x", f.manifest_crc);
  return save_image_encoder(path, model,
                            {{"objective", encoder_objective_name(o.objective)},
                             {"steps", std::to_string(o.steps)},
                             {"batch", std::to_string(o.batch)},
                             {"lr", lr},
                             {"seed", std::to_string(o.seed)},
                             {"shards", fs::absolute(o.shards, ec).lexically_normal().string()},
                             {"shards_manifest_crc32c", crc},
                             {"subsets", subsets},
                             {"view", o.view},
                             {"frames", std::to_string(f.count())},
                             {"loss", l}});
}

Status check_options(const EncoderTrainOptions& o) {
  const EncoderArch& a = o.arch;
  if (a.input < 8 || a.input % (2 * a.grid) != 0)
    return invalid_argument("--image-size must be at least 8 and a multiple of 2 x the pooling grid (" +
                            std::to_string(2 * a.grid) + ")");
  if (a.c1 < 1 || a.c2 < 1 || a.keypoints < 1 || a.grid < 1) return invalid_argument("bad encoder sizes");
  if (o.steps < 1 || o.batch < (o.objective == EncoderObjective::kTcn ? 6 : 1))
    return invalid_argument("--steps must be >= 1 and --batch >= 1 (tcn: >= 6)");
  if (!(o.lr > 0)) return invalid_argument("--lr must be > 0");
  if (o.output.empty()) return invalid_argument("--output is required");
  return {};
}

}  // namespace

Result<EncoderTrainResult> train_image_encoder(const EncoderTrainOptions& o,
                                               const std::function<void(const std::string&)>& progress) {
  ROLD_RETURN_IF_ERROR(check_options(o));
  auto say = [&](const std::string& s) {
    if (progress) progress(s);
  };
  const std::string run_dir = o.output + ".run";
  const std::string state_path = run_dir + "/state.safetensors";
  {
    std::error_code ec;
    fs::create_directories(run_dir, ec);
    if (ec) return io_error("cannot create the run directory: " + ec.message()).at_file(run_dir);
  }
  // One writer per run directory (and so per output), held until the encoder is written.
  ROLD_ASSIGN_OR_RETURN(shards::DirLock lock, shards::DirLock::acquire(run_dir, "rold encoder train"));
  if (!lock.takeover_message().empty()) say("encoder train: " + lock.takeover_message());
  const auto t_load = std::chrono::steady_clock::now();
  ROLD_ASSIGN_OR_RETURN(Frames frames, load_frames(o));
  say("encoder train: " + std::to_string(frames.count()) + " frames in " + std::to_string(frames.clips.size()) +
      " clips of " + std::to_string(frames.subsets.size()) + " subsets (" +
      std::to_string(std::chrono::duration<double>(std::chrono::steady_clock::now() - t_load).count()) + " s)");

  EncoderModel<float> model(o.arch, o.objective, o.objective == EncoderObjective::kTcn ? frames.text_dim : 0);
  Rng init_rng(o.seed);
  model.init(init_rng);
  Adam adam(model.params().num_trainable(), AdamOptions{});
  Rng data_rng(shards::splitmix64(o.seed ^ 0xda7a5eedULL));
  Checkpoint ck;
  EncoderTrainResult result;
  result.frames = frames.count();

  const std::string fingerprint = options_fingerprint(o);
  std::error_code ec;
  if (fs::exists(state_path, ec)) {
    ROLD_RETURN_IF_ERROR(load_state(state_path, fingerprint, model, adam, data_rng, &ck));
    result.resumed = true;
    result.resumed_from = ck.step;
    say("encoder train: resumed at step " + std::to_string(ck.step) + " from " + state_path);
  }

  EncoderModel<float>::Batch batch;
  auto& ps = model.params();
  const auto t0 = std::chrono::steady_clock::now();
  while (ck.step < o.steps) {
    sample_batch(frames, o.objective, o.batch, data_rng, &batch);
    const double loss = model.step(batch, o.threads);
    if (!std::isfinite(loss))
      return internal_error("encoder training diverged (loss " + std::to_string(loss) + ") at step " +
                            std::to_string(ck.step));
    clip_grad_norm(ps.grads().data(), ps.grads().size(), 1.0);
    adam.step(ps.values().data(), ps.grads().data(), cosine_lr(ck.step, kWarmup, o.steps, o.lr, o.lr / 10));
    ++ck.step;
    ck.losses.push_back(loss);
    if (ck.losses.size() > kLossWindow) ck.losses.erase(ck.losses.begin());
    const bool stop_here = o.stop_after > 0 && ck.step == o.stop_after && ck.step < o.steps;
    if (ck.step % o.checkpoint_every == 0 || stop_here)
      ROLD_RETURN_IF_ERROR(save_state(state_path, fingerprint, model, adam, data_rng, ck));
    if (ck.step % 10 == 0 || ck.step == o.steps) {
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      char line[160];
      std::snprintf(line, sizeof line, "encoder train: step %lld/%lld loss %.5f (%.2f s/step)",
                    static_cast<long long>(ck.step), static_cast<long long>(o.steps), loss,
                    s / double(ck.step - result.resumed_from));
      say(line);
    }
    if (stop_here || (o.stop && o.stop->load())) {
      if (!stop_here) ROLD_RETURN_IF_ERROR(save_state(state_path, fingerprint, model, adam, data_rng, ck));
      break;
    }
  }
  result.step = ck.step;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  double mean = 0;
  for (double l : ck.losses) mean += l;
  result.loss = ck.losses.empty() ? 0 : mean / double(ck.losses.size());
  if (ck.step < o.steps) return result;
  ROLD_RETURN_IF_ERROR(save_state(state_path, fingerprint, model, adam, data_rng, ck));
  ROLD_RETURN_IF_ERROR(write_encoder(o.output, o, frames, model, result.loss));
  result.finished = true;
  return result;
}

}  // namespace rold::trainer
