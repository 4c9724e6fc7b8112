// Status and Result: how every rold library reports an expected failure.
//
// A Status is either ok or carries a code, a message and, for data errors, where the
// problem is (file, byte offset, key). Programmer errors assert; exceptions do not cross
// a library boundary.
#pragma once

#include <cassert>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <variant>

namespace rold {

enum class StatusCode {
  kOk = 0,
  kInvalidArgument,  // the caller passed something unusable (flag, option, config value)
  kNotFound,         // a file, subset, episode or key that does not exist
  kAlreadyExists,    // refusing to overwrite something
  kDataLoss,         // stored data is corrupt or truncated (checksum, framing, index)
  kDataError,        // stored data is well formed but not what was expected (schema, shape)
  kIoError,          // the operating system refused (open, read, write, fsync, rename)
  kUnimplemented,    // a valid request for something rold does not support
  kCancelled,        // interrupted by a signal or a stop request
  kInternal,         // a bug: an invariant did not hold
};

// Short stable name of a code, e.g. "data_loss".
const char* status_code_name(StatusCode code);

class [[nodiscard]] Status {
 public:
  Status() = default;  // ok
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {
    assert(code != StatusCode::kOk);
  }

  static Status ok_status() { return Status(); }

  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }
  const std::string& file() const { return file_; }
  std::optional<uint64_t> offset() const { return offset_; }
  const std::string& key() const { return key_; }

  // Location setters, chainable: Status(...).at_file(path).at_offset(o).
  Status& at_file(std::string file) & { file_ = std::move(file); return *this; }
  Status& at_offset(uint64_t offset) & { offset_ = offset; return *this; }
  Status& at_key(std::string key) & { key_ = std::move(key); return *this; }
  Status&& at_file(std::string file) && { file_ = std::move(file); return std::move(*this); }
  Status&& at_offset(uint64_t offset) && { offset_ = offset; return std::move(*this); }
  Status&& at_key(std::string key) && { key_ = std::move(key); return std::move(*this); }

  // "<file>: offset <o>: key '<k>': <message>" with the parts that are known.
  std::string to_string() const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
  std::string file_;
  std::optional<uint64_t> offset_;
  std::string key_;
};

inline Status invalid_argument(std::string m) { return Status(StatusCode::kInvalidArgument, std::move(m)); }
inline Status not_found(std::string m) { return Status(StatusCode::kNotFound, std::move(m)); }
inline Status data_loss(std::string m) { return Status(StatusCode::kDataLoss, std::move(m)); }
inline Status data_error(std::string m) { return Status(StatusCode::kDataError, std::move(m)); }
inline Status io_error(std::string m) { return Status(StatusCode::kIoError, std::move(m)); }
inline Status internal_error(std::string m) { return Status(StatusCode::kInternal, std::move(m)); }

// Result<T>: a value or a non-ok Status.
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : v_(std::move(value)) {}                      // NOLINT: implicit by design
  Result(Status status) : v_(std::move(status)) { assert(!std::get<Status>(v_).ok()); }  // NOLINT

  bool ok() const { return std::holds_alternative<T>(v_); }
  const Status& status() const {
    static const Status kOk;
    return ok() ? kOk : std::get<Status>(v_);
  }
  T& value() & { assert(ok()); return std::get<T>(v_); }
  const T& value() const& { assert(ok()); return std::get<T>(v_); }
  T&& value() && { assert(ok()); return std::get<T>(std::move(v_)); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }

 private:
  std::variant<T, Status> v_;
};

}  // namespace rold

// Propagate a non-ok Status from an expression returning Status.
#define ROLD_RETURN_IF_ERROR(expr)              \
  do {                                          \
    ::rold::Status rold_status_ = (expr);       \
    if (!rold_status_.ok()) return rold_status_; \
  } while (0)

#define ROLD_CONCAT_INNER_(a, b) a##b
#define ROLD_CONCAT_(a, b) ROLD_CONCAT_INNER_(a, b)
// ROLD_ASSIGN_OR_RETURN(auto x, expr): unwrap a Result or return its Status.
#define ROLD_ASSIGN_OR_RETURN(decl, expr)                                   \
  auto ROLD_CONCAT_(rold_result_, __LINE__) = (expr);                        \
  if (!ROLD_CONCAT_(rold_result_, __LINE__).ok())                            \
    return ROLD_CONCAT_(rold_result_, __LINE__).status();                    \
  decl = std::move(ROLD_CONCAT_(rold_result_, __LINE__)).value()
