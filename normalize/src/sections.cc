#include "rold/normalize/sections.h"

#include <type_traits>

#include "rold/normalize/encoder.h"
#include "rold/shards/json_fields.h"

namespace rold::normalize {
namespace {

using json = nlohmann::json;

// "a.b" from a prefix and a key (either may be empty).
std::string join(const std::string& a, const std::string& b) {
  return a.empty() ? b : b.empty() ? a : a + "." + b;
}

// Writes typed values into a JSON object; an unset optional is left out.
class Put {
 public:
  explicit Put(json* j) : j_(*j) {}
  template <class T>
  void operator()(const char* key, const T& v) {
    j_[key] = v;
  }
  template <class T>
  void operator()(const char* key, const std::optional<T>& v) {
    if (v) j_[key] = *v;
  }

 private:
  json& j_;
};

// Each struct's plain fields, listed once for writing and reading: *_fields(s, visit) calls
// visit(name, member) for each, in the order the ingest has always written them. A field's
// JSON key is its member's name.
#define ROLD_FIELD(x) v(#x, s.x)
template <class S, class V>
void ingest_fields(S& s, V&& v) {
  ROLD_FIELD(fingerprint), ROLD_FIELD(units_done), ROLD_FIELD(units_total), ROLD_FIELD(complete), ROLD_FIELD(state),
      ROLD_FIELD(image_encoder), ROLD_FIELD(text_encoder), ROLD_FIELD(image_size), ROLD_FIELD(jpeg_quality),
      ROLD_FIELD(registry);
}
template <class S, class V>
void example_fields(S& s, V&& v) {
  ROLD_FIELD(file), ROLD_FIELD(offset), ROLD_FIELD(episode_index), ROLD_FIELD(reason), ROLD_FIELD(message),
      ROLD_FIELD(key), ROLD_FIELD(episodes_lost);
}
template <class S, class V>
void masked_dim_fields(S& s, V&& v) {
  ROLD_FIELD(dim), ROLD_FIELD(name), ROLD_FIELD(value), ROLD_FIELD(constant), ROLD_FIELD(min), ROLD_FIELD(max),
      ROLD_FIELD(count);
}
template <class S, class V>
void count_fields(S& s, V&& v) {
  ROLD_FIELD(episodes_in), ROLD_FIELD(episodes_out), ROLD_FIELD(steps_in), ROLD_FIELD(steps_out), ROLD_FIELD(bytes_in),
      ROLD_FIELD(gripper_values), ROLD_FIELD(gripper_violations), ROLD_FIELD(drops), ROLD_FIELD(warnings);
}
#undef ROLD_FIELD

// A reading visitor over JsonFields.
auto getter(shards::JsonFields& f) {
  return [&f](const char* key, auto& member) { f.get(key, &member); };
}

// A T from the fields of j: read(fields, t) fills t and returns a Status of its own (a nested
// object's); otherwise the first problem is the error.
template <class T, class Read>
Result<T> read_object(const json& j, Read&& read) {
  T t;
  std::vector<shards::FieldProblem> problems;
  Status st;
  {
    shards::JsonFields f(j, "", &problems);
    st = read(f, t);
  }
  ROLD_RETURN_IF_ERROR(st);
  ROLD_RETURN_IF_ERROR(shards::first_problem(problems));
  return t;
}

// A nested object's error, its key under the field's.
Status nested(const std::string& field, const Status& st) {
  return st.ok() ? st : data_error(st.message()).at_key(join(field, st.key()));
}

}  // namespace

// ---- ingest ---------------------------------------------------------------------------------

Result<ObservationSettings> IngestSection::observation() const {
  ObservationSettings s;
  s.image_size = image_size;
  s.jpeg_quality = jpeg_quality;
  s.keep_jpeg = false;
  ROLD_ASSIGN_OR_RETURN(s.image_encoder,
                        image_encoder == "none" ? std::string("none") : image_encoder_spec(image_encoder));
  ROLD_ASSIGN_OR_RETURN(s.text_encoder, text_encoder_spec(text_encoder));
  return s;
}

json IngestSection::to_json() const {
  json j = json::object();
  ingest_fields(*this, Put(&j));
  return j;
}

Result<IngestSection> IngestSection::from_json(const json& j) {
  return read_object<IngestSection>(j, [](shards::JsonFields& f, IngestSection& s) {
    ingest_fields(s, getter(f));
    return Status();
  });
}

// ---- normalization --------------------------------------------------------------------------

bool MappingRecord::is_identity() const {
  const ActionMapping& m = mapping;
  bool identity = !m.absolute;
  for (int d = 0; d < kActionDim; ++d) identity = identity && m.index[d] == d && m.scale[d] == 1.0;
  return identity && m.gripper.close_is_positive && m.gripper.low == -1.0 && m.gripper.high == 1.0;
}

json MappingRecord::to_json() const {
  const ActionMapping& m = mapping;
  return {{"action_keys", action_keys},
          {"index", m.index},
          {"rotation", rotation_repr_name(m.rotation)},
          {"absolute", m.absolute},
          {"scale", m.scale},
          {"gripper",
           {{"kind", gripper_kind_name(m.gripper.kind)},
            {"close_is_positive", m.gripper.close_is_positive},
            {"threshold", m.gripper.threshold},
            {"range", {m.gripper.low, m.gripper.high}}}},
          {"mask", m.mask()}};
}

Result<MappingRecord> MappingRecord::from_json(const json& j) {
  MappingRecord r;
  ActionMapping& m = r.mapping;
  std::vector<shards::FieldProblem> problems;
  shards::JsonFields f(j, "", &problems);
  f.get("action_keys", &r.action_keys);
  f.get("index", &m.index);
  std::string rotation = rotation_repr_name(m.rotation);
  f.get("rotation", &rotation);
  f.get("absolute", &m.absolute);
  if (const json* scale = f.sub("scale"); scale && scale->is_number())  // one factor for every slot
    m.scale.fill(scale->get<double>());
  else
    f.get("scale", &m.scale);
  std::string gripper_kind = gripper_kind_name(m.gripper.kind);
  if (const json* gj = f.sub("gripper")) {
    shards::JsonFields g(*gj, "gripper", &problems);
    g.get("kind", &gripper_kind);
    g.get("close_is_positive", &m.gripper.close_is_positive);
    g.get("threshold", &m.gripper.threshold);
    std::array<double, 2> range = {m.gripper.low, m.gripper.high};
    g.get("range", &range);
    m.gripper.low = range[0];
    m.gripper.high = range[1];
  }
  ROLD_RETURN_IF_ERROR(shards::first_problem(problems));
  auto rot = parse_rotation_repr(rotation);
  if (!rot.ok()) return data_error(rot.status().message()).at_key("rotation");
  m.rotation = *rot;
  auto kind = parse_gripper_kind(gripper_kind);
  if (!kind.ok()) return data_error(kind.status().message()).at_key("gripper.kind");
  m.gripper.kind = *kind;
  return r;
}

json NormalizationSection::to_json() const {
  json j = normalization.to_json();
  if (mapping) j["mapping"] = mapping->to_json();
  j["views"] = views;
  j["canonical_view"] = canonical_view;
  j["proprioception_for_pretraining"] = proprioception_for_pretraining;
  return j;
}

Result<NormalizationSection> NormalizationSection::from_json(const json& j) {
  ROLD_ASSIGN_OR_RETURN(Normalization n, Normalization::from_json(j));
  auto s = read_object<NormalizationSection>(j, [](shards::JsonFields& f, NormalizationSection& s) {
    if (const json* mj = f.sub("mapping")) {
      auto m = MappingRecord::from_json(*mj);
      if (!m.ok()) return nested("mapping", m.status());
      s.mapping = std::move(m).value();
    }
    f.get("views", &s.views);
    f.get("canonical_view", &s.canonical_view);
    f.get("proprioception_for_pretraining", &s.proprioception_for_pretraining);
    return Status();
  });
  if (s.ok()) s->normalization = std::move(n);
  return s;
}

// ---- filter_report ------------------------------------------------------------------------------

json DropExample::to_json() const {
  json j = json::object();
  example_fields(*this, Put(&j));
  return j;
}

Result<DropExample> DropExample::from_json(const json& j) {
  return read_object<DropExample>(j, [](shards::JsonFields& f, DropExample& e) {
    example_fields(e, getter(f));
    return Status();
  });
}

json EpisodeCounts::to_json(bool with_seconds) const {
  json j = json::object();
  count_fields(*this, Put(&j));
  json examples_json = json::array();
  for (const auto& e : examples) examples_json.push_back(e.to_json());
  j["examples"] = examples_json;
  if (with_seconds) j["seconds"] = seconds;
  return j;
}

Result<EpisodeCounts> EpisodeCounts::from_json(const json& j) {
  return read_object<EpisodeCounts>(j, [](shards::JsonFields& f, EpisodeCounts& c) {
    count_fields(c, getter(f));
    f.get("seconds", &c.seconds);
    const json* ex = f.sub("examples");
    if (!ex) return Status();
    if (!ex->is_array()) f.fail("examples", "expected an array, got " + ex->dump());
    for (size_t i = 0; ex->is_array() && i < ex->size(); ++i) {
      auto e = DropExample::from_json((*ex)[i]);
      if (!e.ok()) return nested("examples[" + std::to_string(i) + "]", e.status());
      c.examples.push_back(std::move(e).value());
    }
    return Status();
  });
}

json MaskedDim::to_json() const {
  json j = json::object();
  masked_dim_fields(*this, Put(&j));
  return j;
}

Result<MaskedDim> MaskedDim::from_json(const json& j) {
  return read_object<MaskedDim>(j, [](shards::JsonFields& f, MaskedDim& m) {
    masked_dim_fields(m, getter(f));
    return Status();
  });
}

json FilterReport::to_json(bool with_seconds) const {
  switch (kind) {
    case Kind::kExcludedByRegistry:
      return {{"excluded", true},
              {"exclude_kind", exclude_kind},
              {"reason", reason},
              {"episodes_in", counts.episodes_in},
              {"episodes_out", 0}};
    case Kind::kMissingInput:
      return {{"excluded", false}, {"status", "missing_input"}, {"episodes_in", 0}, {"episodes_out", 0}};
    case Kind::kIngested:
      break;
  }
  json j = counts.to_json(with_seconds);
  j["excluded"] = excluded;
  if (excluded) {
    j["exclude_kind"] = exclude_kind;
    j["reason"] = reason;
  }
  j["source_episodes"] = source_episodes;
  j["bad_episode_share"] = bad_episode_share;
  j["clipped_share"] = clipped_share;
  j["source"] = source;
  j["lost_episodes"] = lost_episodes;
  json masked = json::array();
  for (const auto& m : masked_dims) masked.push_back(m.to_json());
  j["masked_dims"] = masked;
  return j;
}

Result<FilterReport> FilterReport::from_json(const json& j) {
  std::string status;
  ROLD_ASSIGN_OR_RETURN(FilterReport r, read_object<FilterReport>(j, [&status](shards::JsonFields& f, FilterReport& r) {
                          f.get("status", &status);
                          f.get("excluded", &r.excluded);
                          f.get("exclude_kind", &r.exclude_kind);
                          f.get("reason", &r.reason);
                          if (r.reason.empty()) f.get("exclude_reason", &r.reason);  // older hand-written manifests
                          f.get("source_episodes", &r.source_episodes);
                          f.get("bad_episode_share", &r.bad_episode_share);
                          f.get("clipped_share", &r.clipped_share);
                          f.get("source", &r.source);
                          f.get("lost_episodes", &r.lost_episodes);
                          const json* masked = f.sub("masked_dims");
                          if (!masked) return Status();
                          if (!masked->is_array()) f.fail("masked_dims", "expected an array, got " + masked->dump());
                          for (size_t i = 0; masked->is_array() && i < masked->size(); ++i) {
                            auto m = MaskedDim::from_json((*masked)[i]);
                            if (!m.ok()) return nested("masked_dims[" + std::to_string(i) + "]", m.status());
                            r.masked_dims.push_back(std::move(m).value());
                          }
                          return Status();
                        }));
  ROLD_ASSIGN_OR_RETURN(r.counts, EpisodeCounts::from_json(j));
  if (status == "missing_input")
    r.kind = Kind::kMissingInput;
  else if (r.excluded && !j.contains("drops"))
    r.kind = Kind::kExcludedByRegistry;
  return r;
}

// ---- robomimic --------------------------------------------------------------------------------

json RobomimicSection::to_json() const {
  json masks_json = json::object();
  for (const auto& [k, v] : masks) masks_json[k] = v;
  return {{"env_args", env_args}, {"masks", masks_json}};
}

Result<RobomimicSection> RobomimicSection::from_json(const json& j) {
  return read_object<RobomimicSection>(j, [](shards::JsonFields& f, RobomimicSection& s) {
    if (const json* env_args = f.sub("env_args")) s.env_args = *env_args;
    f.get("masks", &s.masks);
    return Status();
  });
}

// ---- a subset's sections ----------------------------------------------------------------------

Result<SubsetSections> SubsetSections::from_json(const json& sections) {
  SubsetSections s;
  if (!sections.is_object()) return data_error("expected an object").at_key("sections");
  auto read = [&](const char* name, auto* out, auto from) -> Status {
    if (!sections.contains(name)) return {};
    auto r = from(sections[name]);
    if (!r.ok())
      return data_error(r.status().message()).at_key(join("sections." + std::string(name), r.status().key()));
    *out = std::move(r).value();
    return {};
  };
  ROLD_RETURN_IF_ERROR(read(IngestSection::kName, &s.ingest, IngestSection::from_json));
  ROLD_RETURN_IF_ERROR(read(NormalizationSection::kName, &s.normalization, NormalizationSection::from_json));
  ROLD_RETURN_IF_ERROR(read(FilterReport::kName, &s.filter_report, FilterReport::from_json));
  ROLD_RETURN_IF_ERROR(read(RobomimicSection::kName, &s.robomimic, RobomimicSection::from_json));
  return s;
}

}  // namespace rold::normalize
