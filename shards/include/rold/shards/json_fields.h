// Typed reads of a JSON object's fields, for every JSON (or YAML read as JSON) document rold
// reads field by field: configurations, manifest sections. A missing or null field keeps its
// default; a field of another type is a problem naming its dotted key and what was expected
// ("train.steps: expected an integer, got \"x\""); in a strict reader (configurations) an
// unknown key is a problem too, so that a misspelt option is never silently ignored.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/status.h"

namespace rold::shards {

struct FieldProblem {
  std::string key;   // dotted, from the reader's prefix ("" = the object itself)
  std::string what;  // "expected an integer, got \"x\"", "unknown key", ...
  std::string to_string() const { return key.empty() ? what : key + ": " + what; }
};

namespace json_fields_detail {
template <class T>
struct is_optional : std::false_type {};
template <class T>
struct is_optional<std::optional<T>> : std::true_type {};
template <class T>
struct is_vector : std::false_type {};
template <class T>
struct is_vector<std::vector<T>> : std::true_type {};
template <class T>
struct is_array : std::false_type {};
template <class T, size_t N>
struct is_array<std::array<T, N>> : std::true_type {};
template <class T>
struct is_map : std::false_type {};
template <class T>
struct is_map<std::map<std::string, T>> : std::true_type {};
}  // namespace json_fields_detail

// The first problem as a data error whose key is the problem's key (ok when there is none).
Status first_problem(const std::vector<FieldProblem>& problems);

class JsonFields {
 public:
  enum class Unknown { kAllowed, kProblem };
  // prefix names the object in keys ("data" -> "data.horizon"); a JSON that is not an object
  // is a problem at once.
  JsonFields(const nlohmann::json& j, std::string prefix, std::vector<FieldProblem>* problems,
             Unknown unknown = Unknown::kAllowed);
  ~JsonFields();  // with Unknown::kProblem: every key no get/sub asked for

  JsonFields(const JsonFields&) = delete;
  JsonFields& operator=(const JsonFields&) = delete;

  // bool, integers (unsigned ones non-negative), floating point, strings, and optionals,
  // vectors, fixed-size arrays and string-keyed maps of those.
  template <class T>
  void get(std::string_view key, T* out) {
    const nlohmann::json* v = sub(key);
    if (v && !read(*v, out)) fail(key, "expected " + expected<T>() + ", got " + dump_for_message(*v));
  }
  // A field's JSON, marked as read; nullptr when it is missing or null.
  const nlohmann::json* sub(std::string_view key);
  // The dotted key of a field of this object.
  std::string where(std::string_view key) const;
  void fail(std::string_view key, std::string what);

 private:
  template <class T>
  static bool read(const nlohmann::json& v, T* out) {
    if constexpr (std::is_same_v<T, bool>) {
      if (!v.is_boolean()) return false;
      *out = v.get<bool>();
    } else if constexpr (std::is_integral_v<T>) {
      if (!v.is_number_integer()) return false;
      if constexpr (std::is_unsigned_v<T>)
        if (!v.is_number_unsigned() && v.get<int64_t>() < 0) return false;
      *out = v.get<T>();
    } else if constexpr (std::is_floating_point_v<T>) {
      if (!v.is_number()) return false;
      *out = v.get<T>();
    } else if constexpr (std::is_same_v<T, std::string>) {
      if (!v.is_string()) return false;
      *out = v.get<std::string>();
    } else if constexpr (json_fields_detail::is_optional<T>::value) {
      typename T::value_type x{};
      if (!read(v, &x)) return false;
      *out = std::move(x);
    } else if constexpr (json_fields_detail::is_vector<T>::value) {
      if (!v.is_array()) return false;
      T r(v.size());
      for (size_t i = 0; i < v.size(); ++i)
        if (!read(v[i], &r[i])) return false;
      *out = std::move(r);
    } else if constexpr (json_fields_detail::is_array<T>::value) {
      if (!v.is_array() || v.size() != std::tuple_size_v<T>) return false;
      for (size_t i = 0; i < v.size(); ++i)
        if (!read(v[i], &(*out)[i])) return false;
    } else {
      static_assert(json_fields_detail::is_map<T>::value, "a type JsonFields can read");
      if (!v.is_object()) return false;
      T r;
      for (auto it = v.begin(); it != v.end(); ++it)
        if (!read(*it, &r[it.key()])) return false;
      *out = std::move(r);
    }
    return true;
  }

  // A value as JSON text for a message; bytes that are not UTF-8 become U+FFFD, not a throw.
  static std::string dump_for_message(const nlohmann::json& v) {
    return v.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  }
  template <class T>
  static std::string expected() {
    if constexpr (std::is_same_v<T, bool>)
      return "true or false";
    else if constexpr (std::is_integral_v<T>)
      return std::is_unsigned_v<T> ? "a non-negative integer" : "an integer";
    else if constexpr (std::is_floating_point_v<T>)
      return "a number";
    else if constexpr (std::is_same_v<T, std::string>)
      return "a string";
    else if constexpr (json_fields_detail::is_optional<T>::value)
      return expected<typename T::value_type>();
    else if constexpr (json_fields_detail::is_vector<T>::value)
      return "an array of " + plural<typename T::value_type>();
    else if constexpr (json_fields_detail::is_array<T>::value)
      return "an array of " + std::to_string(std::tuple_size_v<T>) + " " + plural<typename T::value_type>();
    else
      return "an object of " + plural<typename T::mapped_type>();
  }
  // "strings", "integers", "true or false values": what an array or object holds.
  template <class T>
  static std::string plural() {
    const std::string one = expected<T>();
    if (one == "true or false") return "true or false values";
    const size_t space = one.find(' ');
    return (space == std::string::npos ? one : one.substr(space + 1)) + "s";
  }

  const nlohmann::json& j_;
  std::string prefix_;
  std::vector<FieldProblem>* problems_;
  Unknown unknown_;
  std::set<std::string, std::less<>> used_;
};

}  // namespace rold::shards
