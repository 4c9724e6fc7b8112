#include "episode.h"

#include <cmath>

#include "skill.h"

namespace rold::ingest {

Out process_episode(const SubsetRun& s, const std::string& input_root, Job& job, WorkerContext& w) {
  Out out;
  out.kind = Job::kEpisode;
  out.subset = job.subset;
  out.unit = job.unit;
  out.bytes = job.bytes;
  const SubsetConfig& cfg = *s.cfg;
  normalize::ObservationTransform& transform = *w.transform;
  auto drop = [&](const std::string& reason, const std::string& message, const std::string& key = "") {
    out.keep = false;
    out.reason = reason;
    out.example.file = rel_path(job.file, input_root);
    out.example.offset = job.offset;
    out.example.episode_index = job.index;
    out.example.reason = reason;
    out.example.message = message;
    if (!key.empty()) out.example.key = key;
    return std::move(out);
  };
  auto fatal = [&](Status st) {
    out.fatal = std::move(st);
    return std::move(out);
  };
  RawEpisode local;
  RawEpisode* raw = &local;
  if (job.raw) {
    raw = &*job.raw;
  } else {
    Status st = decode_tfds_episode(*s.spec, job.payload, job.file, job.offset, &local, &w.view);
    if (!st.ok()) return drop("decode_error", st.message(), st.key());
  }
  raw->source_index = job.index;
  const int64_t T = raw->num_steps;
  out.steps = T;
  if (T < cfg.checks.min_steps)
    return drop("too_short", std::to_string(T) + " steps < min_steps " + std::to_string(cfg.checks.min_steps));

  // ---- the action: the declared keys concatenated per step, checked, mapped ----
  const int D = s.resolved.source_action_dim;
  std::vector<double> src(static_cast<size_t>(T) * D);
  int col = 0;
  for (const FeatureLeaf* leaf : s.resolved.action) {
    const LeafValue* v = raw->find(leaf->path);
    int64_t n = leaf->elements_per_step();
    if (!v || static_cast<int64_t>(v->numbers.size()) != T * n)
      return drop("shape_mismatch", "action leaf has the wrong number of values", leaf->path);
    for (int64_t t = 0; t < T; ++t)
      for (int64_t k = 0; k < n; ++k) {
        double x = v->numbers[t * n + k];
        if (!std::isfinite(x))
          return drop("non_finite_action", "value " + std::to_string(x) + " at step " + std::to_string(t), leaf->path);
        src[t * D + col + k] = x;
      }
    col += static_cast<int>(n);
  }
  if (cfg.mapping.index[normalize::kGripperSlot] >= 0) {
    std::vector<double> graw(static_cast<size_t>(T));
    for (int64_t t = 0; t < T; ++t) graw[t] = src[t * D + cfg.mapping.index[normalize::kGripperSlot]];
    const normalize::GripperCheck g =
        normalize::check_gripper(cfg.mapping.gripper, graw.data(), T, cfg.checks.max_gripper_violation_share);
    out.gripper_violations = g.violations;
    out.gripper_values = g.values;
    if (!g.failure.empty()) return drop("gripper_inconsistent", g.failure);
  }
  shards::Episode e;
  Status ms = normalize::map_action(cfg.mapping, src, D, T, &e.action, &e.action_mask);
  if (!ms.ok()) return drop("mapping_error", ms.message());
  for (size_t i = 0; i < e.action.size(); ++i)
    if (!std::isfinite(e.action[i]))
      return drop("non_finite_action", "unified action is not finite at step " + std::to_string(i / 7));
  const std::string jump = normalize::find_action_jump(e.action.data(), e.action_mask.data(), T,
                                                       cfg.checks.max_position_jump, cfg.checks.max_rotation_jump);
  if (!jump.empty()) return drop("erratic_jump", jump);

  // ---- the state: the registry's keys in order ----
  if (!s.resolved.state.empty()) {
    e.state_dim = s.resolved.state_dim;
    e.state.resize(static_cast<size_t>(T) * e.state_dim);
    std::vector<normalize::StatePart> parts(s.resolved.state.size());
    std::vector<int64_t> sizes(s.resolved.state.size());
    std::vector<const LeafValue*> values(s.resolved.state.size());
    for (size_t i = 0; i < s.resolved.state.size(); ++i) {
      const FeatureLeaf* leaf = s.resolved.state[i];
      values[i] = raw->find(leaf->path);
      sizes[i] = leaf->elements_per_step();
      if (!values[i] || static_cast<int64_t>(values[i]->numbers.size()) != T * sizes[i])
        return drop("shape_mismatch", "state leaf has the wrong number of values", leaf->path);
      parts[i].key = leaf->path;
    }
    for (int64_t t = 0; t < T; ++t) {
      for (size_t i = 0; i < parts.size(); ++i)
        parts[i].values = std::span<const double>(values[i]->numbers.data() + t * sizes[i], sizes[i]);
      Status st = normalize::assemble_state(parts, e.state.data() + t * e.state_dim);
      if (!st.ok()) return drop("non_finite_state", "value at step " + std::to_string(t), st.key());
    }
  }
  if (s.reward) {
    const LeafValue* v = raw->find(s.reward->path);
    if (v && static_cast<int64_t>(v->numbers.size()) == T)
      for (double x : v->numbers) e.reward.push_back(std::isfinite(x) ? static_cast<float>(x) : 0.f);
  }

  // ---- the instruction (per step, as RLDS repeats it) and its embedding ----
  if (s.resolved.instruction) {
    const LeafValue* v = raw->find(s.resolved.instruction->path);
    if (!v) return drop("shape_mismatch", "missing instruction", s.resolved.instruction->path);
    if (s.resolved.instruction->is_numeric()) {  // UTF-8 bytes in an integer tensor, NUL-padded
      int64_t n = s.resolved.instruction->elements_per_step();
      for (int64_t t = 0; t < T; ++t) {
        std::string str;
        for (int64_t k = 0; k < n; ++k) {
          auto c = static_cast<int64_t>(v->numbers[t * n + k]);
          if (c == 0) break;
          str.push_back(static_cast<char>(c));
        }
        e.language_instruction.push_back(std::move(str));
      }
    } else {
      if (static_cast<int64_t>(v->bytes.size()) != T)
        return drop("shape_mismatch", "instruction is not one string per step", s.resolved.instruction->path);
      e.language_instruction = v->bytes;
    }
  } else if (!cfg.instruction.empty()) {
    e.language_instruction.assign(static_cast<size_t>(T), cfg.instruction);
  }
  {
    auto skill = episode_skill(*raw, e.language_instruction);
    if (!skill.ok()) return drop("decode_error", skill.status().message(), skill.status().key());
    e.skill = std::move(skill).value();
  }
  if (transform.settings().text_encoder == "source") {  // the source's own embedding
    if (s.resolved.language_embedding) {
      const LeafValue* v = raw->find(s.resolved.language_embedding->path);
      int64_t n = s.resolved.language_embedding->elements_per_step();
      if (!v || static_cast<int64_t>(v->numbers.size()) != T * n)
        return drop("shape_mismatch", "language embedding has the wrong size", s.resolved.language_embedding->path);
      e.language_embedding_dim = static_cast<int>(n);
      e.language_embedding.reserve(v->numbers.size());
      for (double x : v->numbers) e.language_embedding.push_back(static_cast<float>(x));
    }
  } else if (!e.language_instruction.empty()) {
    const int E = transform.text_dim();
    e.language_embedding_dim = E;
    e.language_embedding.resize(static_cast<size_t>(T) * E);
    for (int64_t t = 0; t < T; ++t) {
      Status st = transform.instruction(e.language_instruction[t], e.language_embedding.data() + t * E);
      if (!st.ok()) return fatal(st);
    }
  }

  // ---- camera views: crop/resize, the stored JPEG, the frozen feature ----
  const int F = transform.feature_dim();
  for (size_t vi = 0; vi < cfg.views.size(); ++vi) {
    const FeatureLeaf* leaf = s.resolved.views[vi];
    const LeafValue* v = raw->find(leaf->path);
    if (!v || static_cast<int64_t>(v->bytes.size()) != T)
      return drop("shape_mismatch", "view '" + cfg.views[vi].name + "' is not one image per step", leaf->path);
    shards::EpisodeView view;
    view.name = cfg.views[vi].name;
    view.feature_dim = F;
    view.feature.resize(static_cast<size_t>(T) * F);
    normalize::SourceImage image;
    image.format = leaf->image_format;
    image.height = static_cast<int>(leaf->shape[0]);
    image.width = static_cast<int>(leaf->shape[1]);
    image.channels = static_cast<int>(leaf->shape[2]);
    for (int64_t t = 0; t < T; ++t) {
      image.bytes = v->bytes[t];
      Status st = transform.load_image(image);
      if (!st.ok())
        return drop("image_error", "view '" + view.name + "' step " + std::to_string(t) + ": " + st.message(),
                    leaf->path);
      if (transform.settings().keep_jpeg) {
        auto jpg = transform.jpeg();
        if (!jpg.ok()) return fatal(jpg.status());
        view.jpeg.push_back(std::move(jpg).value());
      }
      if (F > 0) {
        st = transform.feature(view.feature.data() + t * F);
        if (!st.ok()) return fatal(st);
      }
    }
    e.views.push_back(std::move(view));
  }

  e.subset = cfg.name;
  e.source_file = rel_path(job.file, input_root);
  e.source_episode_index = job.index;
  e.embodiment = cfg.embodiment;
  e.num_steps = T;
  e.action_dim = normalize::kActionDim;
  Status vs = e.validate();
  if (!vs.ok()) return fatal(internal_error("built an invalid episode: " + vs.to_string()));
  out.enc = shards::encode_episode(e, &w.encoder);
  out.action = std::move(e.action);
  out.mask = std::move(e.action_mask);
  out.keep = true;
  return out;
}

Out read_error_outcome(const Job& j, const std::string& input_root) {
  Out o;
  o.kind = j.kind;
  o.subset = j.subset;
  o.unit = j.unit;
  o.reason = j.error.code() == StatusCode::kDataLoss ? "corrupt_record" : "read_error";
  o.lost = j.lost;
  o.example.file = rel_path(j.file, input_root);
  o.example.offset = j.offset;
  o.example.reason = o.reason;
  o.example.message = j.error.message();
  if (!j.error.key().empty()) o.example.key = j.error.key();
  o.example.episodes_lost = j.lost;
  return o;
}

}  // namespace rold::ingest
