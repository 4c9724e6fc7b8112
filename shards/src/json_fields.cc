#include "rold/shards/json_fields.h"

namespace rold::shards {

Status first_problem(const std::vector<FieldProblem>& problems) {
  if (problems.empty()) return {};
  return data_error(problems.front().what).at_key(problems.front().key);
}

JsonFields::JsonFields(const nlohmann::json& j, std::string prefix, std::vector<FieldProblem>* problems,
                       Unknown unknown)
    : j_(j), prefix_(std::move(prefix)), problems_(problems), unknown_(unknown) {
  if (!j_.is_object()) problems_->push_back({prefix_, "expected a mapping"});
}

JsonFields::~JsonFields() {
  if (unknown_ != Unknown::kProblem || !j_.is_object()) return;
  for (const auto& [k, v] : j_.items())
    if (!used_.count(k)) problems_->push_back({where(k), "unknown key"});
}

const nlohmann::json* JsonFields::sub(std::string_view key) {
  used_.emplace(key);
  if (!j_.is_object()) return nullptr;
  auto it = j_.find(key);
  return it == j_.end() || it->is_null() ? nullptr : &*it;
}

std::string JsonFields::where(std::string_view key) const {
  if (prefix_.empty()) return std::string(key);
  return key.empty() ? prefix_ : prefix_ + "." + std::string(key);
}

void JsonFields::fail(std::string_view key, std::string what) {
  problems_->push_back({where(key), std::move(what)});
}

}  // namespace rold::shards
