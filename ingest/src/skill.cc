#include "skill.h"

namespace rold::ingest {

namespace {

bool is_letter(unsigned char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c >= 0x80; }
bool is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\f' || c == '\v'; }

}  // namespace

std::string instruction_verb(std::string_view s) {
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && is_space(s[i])) ++i;
    std::string verb;
    for (; i < s.size() && !is_space(s[i]); ++i) {
      const unsigned char c = static_cast<unsigned char>(s[i]);
      if (!is_letter(c)) continue;  // "pick," -> "pick"; "1." holds none and is skipped
      verb.push_back(c >= 'A' && c <= 'Z' ? static_cast<char>(c - 'A' + 'a') : static_cast<char>(c));
    }
    if (!verb.empty()) return verb;
  }
  return "";
}

Result<std::string> source_skill(const RawEpisode& raw) {
  const LeafValue* v = raw.find(kSkillLeaf);
  if (v == nullptr) return raw.skill;
  const bool text = v->spec && (v->spec->kind == FeatureLeaf::Kind::kText || v->spec->dtype == "string");
  if (!text || v->spec->per_step || v->bytes.size() != 1)
    return data_error("expected one string per episode (a Text feature), got " +
                      std::to_string(text ? v->bytes.size() : v->numbers.size()) + " " + (text ? "strings" : "numbers"))
        .at_key(std::string(kSkillLeaf));
  return v->bytes[0];
}

Result<std::string> episode_skill(const RawEpisode& raw, const std::vector<std::string>& instruction) {
  ROLD_ASSIGN_OR_RETURN(std::string skill, source_skill(raw));
  if (skill.empty() && !instruction.empty()) skill = instruction_verb(instruction[0]);
  return skill;
}

}  // namespace rold::ingest
