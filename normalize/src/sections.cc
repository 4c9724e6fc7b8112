#include "rold/normalize/sections.h"

#include <type_traits>

#include "rold/normalize/encoder.h"

namespace rold::normalize {
namespace {

using json = nlohmann::json;

// "a.b" from a prefix and a key (either may be empty).
std::string join(const std::string& a, const std::string& b) {
  return a.empty() ? b : b.empty() ? a : a + "." + b;
}

// Reads the fields of one JSON object into typed values: a missing field keeps its default,
// a field of the wrong type is the first error, its key the field's name (relative to the
// object: callers that nest objects prefix their field's name).
class Fields {
 public:
  explicit Fields(const json& j) : j_(j) {
    if (!j_.is_object()) fail("", "an object");
  }

  template <class T>
  void get(const char* key, T* out) {
    if (!st_.ok() || !j_.is_object() || !j_.contains(key)) return;
    const json& v = j_[key];
    if (!read(v, out)) fail(key, expected(out));
  }
  // A field that is an object or array handed to a typed from_json.
  template <class T>
  void get_with(const char* key, T* out, Result<T> (*from)(const json&)) {
    if (!st_.ok() || !j_.is_object() || !j_.contains(key)) return;
    auto r = from(j_[key]);
    if (!r.ok()) {
      st_ = data_error(r.status().message()).at_key(join(key, r.status().key()));
      return;
    }
    *out = std::move(r).value();
  }
  bool has(const char* key) const { return j_.is_object() && j_.contains(key); }
  const json& raw(const char* key) const { return j_[key]; }
  void fail(const std::string& key, const std::string& what) {
    if (st_.ok()) st_ = data_error("expected " + what).at_key(key);
  }
  Status status() const { return st_; }

 private:
  static bool read(const json& v, bool* o) { return v.is_boolean() ? (*o = v.get<bool>(), true) : false; }
  static bool read(const json& v, std::string* o) { return v.is_string() ? (*o = v.get<std::string>(), true) : false; }
  static bool read(const json& v, double* o) { return v.is_number() ? (*o = v.get<double>(), true) : false; }
  static bool read(const json& v, uint64_t* o) {
    if (v.is_number_unsigned() || (v.is_number_integer() && v.get<int64_t>() >= 0)) return *o = v.get<uint64_t>(), true;
    return false;
  }
  static bool read(const json& v, int64_t* o) { return v.is_number_integer() ? (*o = v.get<int64_t>(), true) : false; }
  static bool read(const json& v, int* o) { return v.is_number_integer() ? (*o = v.get<int>(), true) : false; }
  template <class T>
  static bool read(const json& v, std::optional<T>* o) {
    T x{};
    if (!read(v, &x)) return false;
    *o = x;
    return true;
  }
  template <class T>
  static bool read(const json& v, std::vector<T>* o) {
    if (!v.is_array()) return false;
    std::vector<T> out(v.size());
    for (size_t i = 0; i < v.size(); ++i)
      if (!read(v[i], &out[i])) return false;
    *o = std::move(out);
    return true;
  }
  template <class T, size_t N>
  static bool read(const json& v, std::array<T, N>* o) {
    if (!v.is_array() || v.size() != N) return false;
    for (size_t i = 0; i < N; ++i)
      if (!read(v[i], &(*o)[i])) return false;
    return true;
  }
  static bool read(const json& v, std::map<std::string, uint64_t>* o) {
    if (!v.is_object()) return false;
    std::map<std::string, uint64_t> out;
    for (auto it = v.begin(); it != v.end(); ++it)
      if (!read(*it, &out[it.key()])) return false;
    *o = std::move(out);
    return true;
  }
  static bool read(const json& v, std::map<std::string, std::vector<std::string>>* o) {
    if (!v.is_object()) return false;
    std::map<std::string, std::vector<std::string>> out;
    for (auto it = v.begin(); it != v.end(); ++it)
      if (!read(*it, &out[it.key()])) return false;
    *o = std::move(out);
    return true;
  }

  static std::string expected(const bool*) { return "a boolean"; }
  static std::string expected(const std::string*) { return "a string"; }
  static std::string expected(const double*) { return "a number"; }
  static std::string expected(const uint64_t*) { return "a non-negative integer"; }
  static std::string expected(const int64_t*) { return "an integer"; }
  static std::string expected(const int*) { return "an integer"; }
  template <class T>
  static std::string expected(const std::optional<T>*) {
    return expected(static_cast<const T*>(nullptr));
  }
  template <class T>
  static std::string expected(const std::vector<T>*) {
    return "an array of " + expected(static_cast<const T*>(nullptr)).substr(2) + "s";
  }
  template <class T, size_t N>
  static std::string expected(const std::array<T, N>*) {
    return "an array of " + std::to_string(N) + " " + expected(static_cast<const T*>(nullptr)).substr(2) + "s";
  }
  static std::string expected(const std::map<std::string, uint64_t>*) { return "an object of non-negative integers"; }
  static std::string expected(const std::map<std::string, std::vector<std::string>>*) {
    return "an object of string arrays";
  }

  const json& j_;
  Status st_;
};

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
void count_fields(S& s, V&& v) {
  ROLD_FIELD(episodes_in), ROLD_FIELD(episodes_out), ROLD_FIELD(steps_in), ROLD_FIELD(steps_out), ROLD_FIELD(bytes_in),
      ROLD_FIELD(gripper_values), ROLD_FIELD(gripper_violations), ROLD_FIELD(drops), ROLD_FIELD(warnings);
}
#undef ROLD_FIELD

// A reading visitor over Fields.
auto getter(Fields& f) {
  return [&f](const char* key, auto& member) { f.get(key, &member); };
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
  IngestSection s;
  Fields f(j);
  ingest_fields(s, getter(f));
  ROLD_RETURN_IF_ERROR(f.status());
  return s;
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
  Fields f(j);
  f.get("action_keys", &r.action_keys);
  f.get("index", &m.index);
  std::string rotation = rotation_repr_name(m.rotation);
  f.get("rotation", &rotation);
  f.get("absolute", &m.absolute);
  if (f.has("scale") && f.raw("scale").is_number()) {  // one factor for every slot
    double s = f.raw("scale").get<double>();
    m.scale.fill(s);
  } else {
    f.get("scale", &m.scale);
  }
  std::string gripper_kind = gripper_kind_name(m.gripper.kind);
  if (f.has("gripper")) {
    Fields g(f.raw("gripper"));
    g.get("kind", &gripper_kind);
    g.get("close_is_positive", &m.gripper.close_is_positive);
    g.get("threshold", &m.gripper.threshold);
    std::array<double, 2> range = {m.gripper.low, m.gripper.high};
    g.get("range", &range);
    m.gripper.low = range[0];
    m.gripper.high = range[1];
    if (!g.status().ok()) return data_error(g.status().message()).at_key(join("gripper", g.status().key()));
  }
  ROLD_RETURN_IF_ERROR(f.status());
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
  NormalizationSection s;
  ROLD_ASSIGN_OR_RETURN(s.normalization, Normalization::from_json(j));
  Fields f(j);
  f.get_with(
      "mapping", &s.mapping, +[](const json& m) -> Result<std::optional<MappingRecord>> {
        ROLD_ASSIGN_OR_RETURN(MappingRecord r, MappingRecord::from_json(m));
        return std::optional<MappingRecord>(std::move(r));
      });
  f.get("views", &s.views);
  f.get("canonical_view", &s.canonical_view);
  f.get("proprioception_for_pretraining", &s.proprioception_for_pretraining);
  ROLD_RETURN_IF_ERROR(f.status());
  return s;
}

// ---- filter_report ------------------------------------------------------------------------------

json DropExample::to_json() const {
  json j = json::object();
  example_fields(*this, Put(&j));
  return j;
}

Result<DropExample> DropExample::from_json(const json& j) {
  DropExample e;
  Fields f(j);
  example_fields(e, getter(f));
  ROLD_RETURN_IF_ERROR(f.status());
  return e;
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
  EpisodeCounts c;
  Fields f(j);
  count_fields(c, getter(f));
  f.get("seconds", &c.seconds);
  if (f.has("examples")) {
    const json& ex = f.raw("examples");
    if (!ex.is_array()) f.fail("examples", "an array");
    for (size_t i = 0; ex.is_array() && i < ex.size(); ++i) {
      auto e = DropExample::from_json(ex[i]);
      if (!e.ok())
        return data_error(e.status().message()).at_key(join("examples[" + std::to_string(i) + "]", e.status().key()));
      c.examples.push_back(std::move(e).value());
    }
  }
  ROLD_RETURN_IF_ERROR(f.status());
  return c;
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
  return j;
}

Result<FilterReport> FilterReport::from_json(const json& j) {
  FilterReport r;
  Fields f(j);
  std::string status;
  f.get("status", &status);
  f.get("excluded", &r.excluded);
  f.get("exclude_kind", &r.exclude_kind);
  f.get("reason", &r.reason);
  if (r.reason.empty()) f.get("exclude_reason", &r.reason);  // older hand-written manifests
  f.get("source_episodes", &r.source_episodes);
  f.get("bad_episode_share", &r.bad_episode_share);
  f.get("clipped_share", &r.clipped_share);
  f.get("source", &r.source);
  ROLD_RETURN_IF_ERROR(f.status());
  ROLD_ASSIGN_OR_RETURN(r.counts, EpisodeCounts::from_json(j));
  if (status == "missing_input")
    r.kind = Kind::kMissingInput;
  else if (r.excluded && !f.has("drops"))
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
  RobomimicSection s;
  Fields f(j);
  if (f.has("env_args")) s.env_args = f.raw("env_args");
  f.get("masks", &s.masks);
  ROLD_RETURN_IF_ERROR(f.status());
  return s;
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
