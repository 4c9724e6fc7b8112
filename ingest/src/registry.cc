#include "rold/ingest/registry.h"

#include <algorithm>
#include <set>

#include <yaml-cpp/yaml.h>

#include "rold/shards/file_io.h"
#include "rold/shards/utf8.h"
#include "rold/shards/yaml_tree.h"

namespace rold::ingest {
namespace {

using normalize::GripperConvention;

struct Ctx {
  const std::string& path;
  std::string where;  // "subset 'x'" or "defaults"
  Status error(const std::string& field, const std::string& what) const {
    return invalid_argument("registry: " + where + ": " + what).at_file(path).at_key(field);
  }
};

Status check_fields(const Ctx& c, const YAML::Node& n, const std::string& prefix,
                    const std::set<std::string>& allowed) {
  if (!n.IsMap()) return c.error(prefix, "expected a mapping");
  for (auto it = n.begin(); it != n.end(); ++it) {
    std::string k = it->first.as<std::string>();
    if (!allowed.count(k)) {
      std::string list;
      for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
      return c.error(prefix.empty() ? k : prefix + "." + k, "unknown field (expected one of: " + list + ")");
    }
  }
  return {};
}

template <typename T>
Status get(const Ctx& c, const YAML::Node& n, const std::string& key, const std::string& field, T* out) {
  YAML::Node v = n[key];
  if (!v) return {};
  try {
    *out = v.as<T>();
  } catch (const YAML::Exception&) {
    return c.error(field, "has the wrong type");
  }
  return {};
}

Status parse_checks(const Ctx& c, const YAML::Node& n, const std::string& prefix, QualityChecks* q) {
  if (!n) return {};
  ROLD_RETURN_IF_ERROR(check_fields(c, n, prefix,
                                    {"min_steps", "max_position_jump", "max_rotation_jump",
                                     "max_gripper_violation_share", "max_bad_episode_share", "max_clipped_share"}));
  ROLD_RETURN_IF_ERROR(get(c, n, "min_steps", prefix + ".min_steps", &q->min_steps));
  ROLD_RETURN_IF_ERROR(get(c, n, "max_position_jump", prefix + ".max_position_jump", &q->max_position_jump));
  ROLD_RETURN_IF_ERROR(get(c, n, "max_rotation_jump", prefix + ".max_rotation_jump", &q->max_rotation_jump));
  ROLD_RETURN_IF_ERROR(get(c, n, "max_gripper_violation_share", prefix + ".max_gripper_violation_share",
                           &q->max_gripper_violation_share));
  ROLD_RETURN_IF_ERROR(get(c, n, "max_bad_episode_share", prefix + ".max_bad_episode_share", &q->max_bad_episode_share));
  ROLD_RETURN_IF_ERROR(get(c, n, "max_clipped_share", prefix + ".max_clipped_share", &q->max_clipped_share));
  if (q->min_steps < 1) return c.error(prefix + ".min_steps", "must be at least 1");
  for (double s : {q->max_bad_episode_share, q->max_clipped_share, q->max_gripper_violation_share})
    if (s < 0 || s > 1) return c.error(prefix, "shares must be in [0, 1]");
  return {};
}

bool valid_view_name(const std::string& s) {
  if (s.empty() || s == "state") return false;
  return std::all_of(s.begin(), s.end(), [](char ch) {
    return (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_';
  });
}

bool valid_subset_name(const std::string& s) {
  if (s.empty() || s == "." || s == "..") return false;
  return std::all_of(s.begin(), s.end(), [](char ch) {
    return std::isalnum(static_cast<unsigned char>(ch)) || ch == '_' || ch == '.' || ch == '-';
  });
}

Status parse_subset(const std::string& path, const std::string& name, const YAML::Node& n,
                    const RegistryDefaults& d, SubsetConfig* s) {
  Ctx c{path, "subset '" + name + "'"};
  ROLD_RETURN_IF_ERROR(check_fields(c, n, "",
                                    {"dataset", "format", "embodiment", "include", "exclude_kind", "reason",
                                     "downstream", "action", "gripper", "views", "canonical_view", "instruction",
                                     "instruction_text", "language_embedding", "state", "checks"}));
  s->name = name;
  if (!valid_subset_name(name)) return c.error("", "subset names must match [A-Za-z0-9_.-]+");
  s->dataset = name;
  s->checks = d.checks;
  ROLD_RETURN_IF_ERROR(get(c, n, "dataset", "dataset", &s->dataset));
  ROLD_RETURN_IF_ERROR(get(c, n, "format", "format", &s->format));
  ROLD_RETURN_IF_ERROR(get(c, n, "embodiment", "embodiment", &s->embodiment));
  ROLD_RETURN_IF_ERROR(get(c, n, "include", "include", &s->include));
  ROLD_RETURN_IF_ERROR(get(c, n, "exclude_kind", "exclude_kind", &s->exclude_kind));
  ROLD_RETURN_IF_ERROR(get(c, n, "reason", "reason", &s->exclude_reason));
  ROLD_RETURN_IF_ERROR(get(c, n, "downstream", "downstream", &s->downstream));
  if (s->format != "tfds" && s->format != "robomimic")
    return c.error("format", "must be tfds or robomimic, not '" + s->format + "'");
  if (!s->include) {
    static const std::set<std::string> kinds = {"navigation", "bimanual", "ambiguous_action", "erratic", "other"};
    if (!kinds.count(s->exclude_kind))
      return c.error("exclude_kind", "an excluded subset needs exclude_kind: navigation, bimanual, "
                                     "ambiguous_action, erratic or other");
    if (s->exclude_reason.empty()) return c.error("reason", "an excluded subset needs a reason");
    return {};
  }
  if (s->embodiment.empty()) s->embodiment = name;

  // action
  YAML::Node a = n["action"];
  if (!a) return c.error("action", "an included subset needs an action mapping");
  ROLD_RETURN_IF_ERROR(check_fields(c, a, "action", {"keys", "index", "rotation", "rotation_offset", "absolute", "scale"}));
  ROLD_RETURN_IF_ERROR(get(c, a, "keys", "action.keys", &s->action_keys));
  if (s->action_keys.empty()) return c.error("action.keys", "needs at least one source key");
  YAML::Node idx = a["index"];
  if (!idx || !idx.IsSequence() || idx.size() != 7)
    return c.error("action.index", "needs 7 entries (x, y, z, roll, pitch, yaw, gripper), -1 or null = absent");
  for (size_t i = 0; i < 7; ++i) {
    if (idx[i].IsNull()) {
      s->mapping.index[i] = -1;
      continue;
    }
    try {
      s->mapping.index[i] = idx[i].as<int>();
    } catch (const YAML::Exception&) {
      return c.error("action.index", "entry " + std::to_string(i) + " is not an integer");
    }
  }
  std::string rot = "none";
  ROLD_RETURN_IF_ERROR(get(c, a, "rotation", "action.rotation", &rot));
  auto r = normalize::parse_rotation_repr(rot);
  if (!r.ok()) return c.error("action.rotation", r.status().message());
  s->mapping.rotation = *r;
  ROLD_RETURN_IF_ERROR(get(c, a, "rotation_offset", "action.rotation_offset", &s->mapping.rotation_offset));
  ROLD_RETURN_IF_ERROR(get(c, a, "absolute", "action.absolute", &s->mapping.absolute));
  if (YAML::Node sc = a["scale"]) {
    if (sc.IsScalar()) {
      double v = 1;
      ROLD_RETURN_IF_ERROR(get(c, a, "scale", "action.scale", &v));
      for (int i = 0; i < 6; ++i) s->mapping.scale[i] = v;
    } else if (sc.IsSequence() && (sc.size() == 6 || sc.size() == 7)) {
      for (size_t i = 0; i < sc.size(); ++i) {
        try {
          s->mapping.scale[i] = sc[i].as<double>();
        } catch (const YAML::Exception&) {
          return c.error("action.scale", "entries must be numbers");
        }
      }
    } else {
      return c.error("action.scale", "must be a number or a list of 6 (or 7) numbers");
    }
  }
  // gripper
  if (YAML::Node g = n["gripper"]) {
    ROLD_RETURN_IF_ERROR(check_fields(c, g, "gripper", {"kind", "close_is_positive", "threshold", "range", "tolerance"}));
    std::string kind = "none";
    ROLD_RETURN_IF_ERROR(get(c, g, "kind", "gripper.kind", &kind));
    auto k = normalize::parse_gripper_kind(kind);
    if (!k.ok()) return c.error("gripper.kind", k.status().message());
    GripperConvention& gc = s->mapping.gripper;
    gc.kind = *k;
    if (gc.kind == GripperConvention::Kind::kRelative) {
      gc.low = -1;
      gc.high = 1;
      gc.threshold = 0.1;
    }
    if (YAML::Node rg = g["range"]) {
      if (!rg.IsSequence() || rg.size() != 2) return c.error("gripper.range", "must be [low, high]");
      gc.low = rg[0].as<double>();
      gc.high = rg[1].as<double>();
      if (!(gc.high > gc.low)) return c.error("gripper.range", "needs low < high");
      if (gc.kind != GripperConvention::Kind::kRelative) gc.threshold = (gc.low + gc.high) / 2;
    }
    if (!g["close_is_positive"]) return c.error("gripper.close_is_positive", "must be declared (true or false)");
    ROLD_RETURN_IF_ERROR(get(c, g, "close_is_positive", "gripper.close_is_positive", &gc.close_is_positive));
    ROLD_RETURN_IF_ERROR(get(c, g, "threshold", "gripper.threshold", &gc.threshold));
    ROLD_RETURN_IF_ERROR(get(c, g, "tolerance", "gripper.tolerance", &gc.tolerance));
  }
  Status ms = s->mapping.check(1 << 20);  // structural checks; the real dimension comes with the data
  if (!ms.ok()) return c.error("action", ms.message());

  // views
  if (YAML::Node v = n["views"]) {
    if (!v.IsMap()) return c.error("views", "must map view names to source keys");
    for (auto it = v.begin(); it != v.end(); ++it) {
      ViewSpec vs{it->first.as<std::string>(), it->second.as<std::string>()};
      if (!valid_view_name(vs.name)) return c.error("views." + vs.name, "view names must match [a-z0-9_]+ (not 'state')");
      s->views.push_back(vs);
    }
  }
  ROLD_RETURN_IF_ERROR(get(c, n, "canonical_view", "canonical_view", &s->canonical_view));
  if (!s->views.empty()) {
    if (s->canonical_view.empty()) s->canonical_view = s->views.front().name;
    bool found = std::any_of(s->views.begin(), s->views.end(),
                             [&](const ViewSpec& v) { return v.name == s->canonical_view; });
    if (!found) return c.error("canonical_view", "'" + s->canonical_view + "' is not one of the views");
  } else if (!s->canonical_view.empty()) {
    return c.error("canonical_view", "declared without views");
  }
  ROLD_RETURN_IF_ERROR(get(c, n, "instruction", "instruction", &s->instruction_key));
  ROLD_RETURN_IF_ERROR(get(c, n, "instruction_text", "instruction_text", &s->instruction));
  ROLD_RETURN_IF_ERROR(get(c, n, "language_embedding", "language_embedding", &s->language_embedding_key));
  if (YAML::Node st = n["state"]) {
    if (st.IsScalar()) s->state_keys.push_back(st.as<std::string>());
    else ROLD_RETURN_IF_ERROR(get(c, n, "state", "state", &s->state_keys));
  }
  ROLD_RETURN_IF_ERROR(parse_checks(c, n["checks"], "checks", &s->checks));
  return {};
}

}  // namespace

const SubsetConfig* Registry::find(const std::string& name) const {
  for (const auto& s : subsets)
    if (s.name == name) return &s;
  return nullptr;
}

Result<Registry> load_registry(const std::string& path) {
  ROLD_ASSIGN_OR_RETURN(std::string text, shards::read_file(path));
  return parse_registry(text, path);
}

Result<Registry> parse_registry(const std::string& text, const std::string& path) {
  Registry reg;
  reg.path = path;
  // Its strings end up in the manifest's JSON, which must be UTF-8.
  if (const size_t bad = shards::utf8_invalid_at(text); bad != std::string::npos)
    return invalid_argument("registry: not UTF-8 text (byte " + std::to_string(bad) + ")").at_file(path).at_offset(bad);
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    return invalid_argument("registry: not valid YAML: " + std::string(e.what())).at_file(path);
  }
  if (Status t = shards::check_yaml_tree(root); !t.ok())
    return invalid_argument("registry: " + t.message()).at_file(path);
  try {
    Ctx top{path, "top level"};
    ROLD_RETURN_IF_ERROR(check_fields(top, root, "", {"version", "defaults", "subsets"}));
    int version = 1;
    ROLD_RETURN_IF_ERROR(get(top, root, "version", "version", &version));
    if (version != 1) return top.error("version", "only version 1 is supported");
    if (YAML::Node d = root["defaults"]) {
      Ctx c{path, "defaults"};
      ROLD_RETURN_IF_ERROR(check_fields(c, d, "defaults",
                                        {"image_size", "jpeg_quality", "keep_jpeg", "image_encoder", "text_encoder",
                                         "low_quantile", "high_quantile", "checks"}));
      RegistryDefaults& df = reg.defaults;
      ROLD_RETURN_IF_ERROR(get(c, d, "image_size", "defaults.image_size", &df.image_size));
      ROLD_RETURN_IF_ERROR(get(c, d, "jpeg_quality", "defaults.jpeg_quality", &df.jpeg_quality));
      ROLD_RETURN_IF_ERROR(get(c, d, "keep_jpeg", "defaults.keep_jpeg", &df.keep_jpeg));
      ROLD_RETURN_IF_ERROR(get(c, d, "image_encoder", "defaults.image_encoder", &df.image_encoder));
      ROLD_RETURN_IF_ERROR(get(c, d, "text_encoder", "defaults.text_encoder", &df.text_encoder));
      ROLD_RETURN_IF_ERROR(get(c, d, "low_quantile", "defaults.low_quantile", &df.low_quantile));
      ROLD_RETURN_IF_ERROR(get(c, d, "high_quantile", "defaults.high_quantile", &df.high_quantile));
      ROLD_RETURN_IF_ERROR(parse_checks(c, d["checks"], "defaults.checks", &df.checks));
      if (df.image_size < 8 || df.image_size > 4096) return c.error("defaults.image_size", "must be in 8..4096");
      if (df.jpeg_quality < 1 || df.jpeg_quality > 100) return c.error("defaults.jpeg_quality", "must be in 1..100");
      if (!(df.low_quantile >= 0 && df.low_quantile < df.high_quantile && df.high_quantile <= 1))
        return c.error("defaults.low_quantile", "needs 0 <= low_quantile < high_quantile <= 1");
    }
    YAML::Node subs = root["subsets"];
    if (!subs || !subs.IsMap() || subs.size() == 0) return top.error("subsets", "needs a mapping of subsets");
    std::set<std::string> names;
    for (auto it = subs.begin(); it != subs.end(); ++it) {
      std::string name = it->first.as<std::string>();
      if (!names.insert(name).second) return top.error("subsets." + name, "declared twice");
      SubsetConfig s;
      ROLD_RETURN_IF_ERROR(parse_subset(path, name, it->second, reg.defaults, &s));
      reg.subsets.push_back(std::move(s));
    }
  } catch (const YAML::Exception& e) {
    return invalid_argument("registry: " + std::string(e.what())).at_file(path);
  }
  std::sort(reg.subsets.begin(), reg.subsets.end(),
            [](const SubsetConfig& a, const SubsetConfig& b) { return a.name < b.name; });
  return reg;
}

std::string step_key(const FeatureSpec& spec, const std::string& key) { return spec.steps_name + "/" + key; }

Result<ResolvedSubset> resolve_subset(const SubsetConfig& cfg, const FeatureSpec& spec) {
  ResolvedSubset r;
  auto err = [&](const std::string& key, const std::string& what) {
    return data_error("subset '" + cfg.name + "': " + what).at_key(key);
  };
  auto numeric_leaf = [&](const std::string& key, const char* role, bool allow_rank2,
                          const FeatureLeaf** out) -> Status {
    std::string full = step_key(spec, key);
    const FeatureLeaf* l = spec.find(full);
    if (!l) return err(full, std::string(role) + " key is not in features.json");
    if (!l->per_step) return err(full, std::string(role) + " key must be a per-step leaf");
    if (!l->is_numeric()) return err(full, std::string(role) + " key must be a numeric tensor, found dtype " + l->dtype);
    if (l->shape.size() > (allow_rank2 ? 2u : 1u))
      return err(full, std::string(role) + " key must be a scalar or a vector per step, found rank " +
                           std::to_string(l->shape.size()));
    *out = l;
    return {};
  };
  for (const auto& k : cfg.action_keys) {
    const FeatureLeaf* l = nullptr;
    ROLD_RETURN_IF_ERROR(numeric_leaf(k, "action", false, &l));
    r.action.push_back(l);
    r.source_action_dim += static_cast<int>(l->elements_per_step());
  }
  Status ms = cfg.mapping.check(r.source_action_dim);
  if (!ms.ok()) return err(step_key(spec, cfg.action_keys.front()), "action mapping does not fit: " + ms.message());
  for (const auto& v : cfg.views) {
    std::string full = step_key(spec, v.key);
    const FeatureLeaf* l = spec.find(full);
    if (!l) return err(full, "view '" + v.name + "' key is not in features.json");
    if (l->kind != FeatureLeaf::Kind::kImage || !l->per_step)
      return err(full, "view '" + v.name + "' key is not a per-step Image");
    if (l->dtype != "uint8") return err(full, "view '" + v.name + "' must be an 8-bit image, found " + l->dtype);
    if (l->shape[2] != 1 && l->shape[2] != 3 && l->shape[2] != 4)
      return err(full, "view '" + v.name + "' must have 1, 3 or 4 channels");
    r.views.push_back(l);
  }
  if (!cfg.instruction_key.empty()) {
    std::string full = step_key(spec, cfg.instruction_key);
    const FeatureLeaf* l = spec.find(full);
    if (!l) return err(full, "instruction key is not in features.json");
    bool text = l->kind == FeatureLeaf::Kind::kText || (l->kind == FeatureLeaf::Kind::kTensor && l->dtype == "string");
    bool byte_tensor = l->is_numeric() && l->shape.size() == 1 && l->dtype.find("int") != std::string::npos;
    if (!l->per_step || !(text || byte_tensor))
      return err(full, "instruction key must be a per-step Text, string tensor or integer byte tensor");
    r.instruction = l;
  }
  if (!cfg.language_embedding_key.empty()) {
    const FeatureLeaf* l = nullptr;
    ROLD_RETURN_IF_ERROR(numeric_leaf(cfg.language_embedding_key, "language_embedding", false, &l));
    r.language_embedding = l;
  }
  for (const auto& k : cfg.state_keys) {
    const FeatureLeaf* l = nullptr;
    ROLD_RETURN_IF_ERROR(numeric_leaf(k, "state", false, &l));
    r.state.push_back(l);
    r.state_dim += static_cast<int>(l->elements_per_step());
  }
  return r;
}

}  // namespace rold::ingest
