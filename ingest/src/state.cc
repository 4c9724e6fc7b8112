#include "state.h"

namespace rold::ingest {

using json = nlohmann::json;

std::string IngestState::to_string() const {
  json j = {{"fingerprint", fingerprint}, {"units_done", units_done}, {"subsets", json::object()}};
  for (const auto& [name, s] : subsets)
    j["subsets"][name] = {{"stats", s.stats.to_json()}, {"counters", s.counts.to_json(true)}};
  return j.dump();
}

Result<IngestState> IngestState::parse(std::string_view text) {
  json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return data_error("ingest state is not a JSON object");
  IngestState st;
  if (j.contains("fingerprint") && j["fingerprint"].is_string()) st.fingerprint = j["fingerprint"].get<std::string>();
  if (!j.contains("units_done") || !j["units_done"].is_number_unsigned())
    return data_error("ingest state has no units_done").at_key("units_done");
  st.units_done = j["units_done"].get<uint64_t>();
  if (!j.contains("subsets")) return st;
  if (!j["subsets"].is_object()) return data_error("expected an object").at_key("subsets");
  for (auto it = j["subsets"].begin(); it != j["subsets"].end(); ++it) {
    const std::string where = "subsets." + it.key();
    if (!it->is_object()) return data_error("expected an object").at_key(where);
    Subset s;
    auto stats = normalize::ActionStats::from_json(it->value("stats", json()));
    if (!stats.ok()) return data_error(stats.status().message()).at_key(where + ".stats");
    s.stats = std::move(stats).value();
    auto counts = normalize::EpisodeCounts::from_json(it->value("counters", json::object()));
    if (!counts.ok()) return data_error(counts.status().message()).at_key(where + ".counters." + counts.status().key());
    s.counts = std::move(counts).value();
    st.subsets.emplace(it.key(), std::move(s));
  }
  return st;
}

}  // namespace rold::ingest
