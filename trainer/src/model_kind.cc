#include "rold/trainer/model_kind.h"

#include <string>

namespace rold::trainer {

namespace {
constexpr ModelKind kKinds[] = {ModelKind::kAta,        ModelKind::kAct, ModelKind::kLpg,
                                ModelKind::kLpgRegress, ModelKind::kDp,  ModelKind::kLisa};
}  // namespace

const char* model_kind_name(ModelKind kind) {
  switch (kind) {
    case ModelKind::kAta:
      return "ata";
    case ModelKind::kAct:
      return "act";
    case ModelKind::kLpg:
      return "lpg";
    case ModelKind::kLpgRegress:
      return "lpg_regress";
    case ModelKind::kDp:
      return "dp";
    case ModelKind::kLisa:
      return "lisa";
  }
  return "?";  // not reached: every enumerator is named above
}

Result<ModelKind> parse_model_kind(std::string_view name) {
  std::string known;
  for (ModelKind k : kKinds) {
    if (name == model_kind_name(k)) return k;
    known += (known.empty() ? "" : ", ") + std::string(model_kind_name(k));
  }
  return invalid_argument("unknown model kind '" + std::string(name) + "' (" + known + ")");
}

}  // namespace rold::trainer
