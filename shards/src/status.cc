#include "rold/shards/status.h"

namespace rold {

const char* status_code_name(StatusCode code) {
  switch (code) {
    case StatusCode::kOk: return "ok";
    case StatusCode::kInvalidArgument: return "invalid_argument";
    case StatusCode::kNotFound: return "not_found";
    case StatusCode::kAlreadyExists: return "already_exists";
    case StatusCode::kDataLoss: return "data_loss";
    case StatusCode::kDataError: return "data_error";
    case StatusCode::kIoError: return "io_error";
    case StatusCode::kUnimplemented: return "unimplemented";
    case StatusCode::kCancelled: return "cancelled";
    case StatusCode::kInternal: return "internal";
  }
  return "unknown";
}

std::string Status::to_string() const {
  if (ok()) return "ok";
  std::string s;
  if (!file_.empty()) s += file_ + ": ";
  if (offset_) s += "offset " + std::to_string(*offset_) + ": ";
  if (!key_.empty()) s += "key '" + key_ + "': ";
  s += message_;
  return s;
}

}  // namespace rold
