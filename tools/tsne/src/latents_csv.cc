// latents.csv reader and writer.
#include "rold/tsne/latents_csv.h"

#include <charconv>
#include <cmath>
#include <cstdlib>

#include "rold/shards/file_io.h"

namespace rold::tsne {
namespace {

constexpr const char* kFixed[] = {"subset", "episode", "step", "skill", "instruction"};

// Splits one CSV record starting at pos (RFC 4180: quoted fields, "" inside quotes, CRLF ok).
// Returns fields with their 1-based start columns; advances pos past the line; counts lines
// consumed by quoted newlines in *extra_lines.
Status split_record(const std::string& s, size_t* pos, const std::string& where_prefix, size_t line,
                    std::vector<std::string>* fields, std::vector<size_t>* cols, size_t* extra_lines) {
  fields->clear();
  cols->clear();
  *extra_lines = 0;
  size_t i = *pos, line_start = *pos;
  std::string f;
  bool quoted = false, was_quoted = false;
  size_t col = 1;
  cols->push_back(1);
  for (;;) {
    if (i >= s.size()) {
      if (quoted)
        return data_error(where_prefix + ":" + std::to_string(line) + ":" + std::to_string(cols->back()) +
                          ": unterminated quoted field");
      fields->push_back(f);
      break;
    }
    char c = s[i];
    if (quoted) {
      if (c == '"') {
        if (i + 1 < s.size() && s[i + 1] == '"') {
          f += '"';
          i += 2;
          continue;
        }
        quoted = false;
        ++i;
        continue;
      }
      if (c == '\n') ++*extra_lines;
      f += c;
      ++i;
      continue;
    }
    if (c == '"' && f.empty() && !was_quoted) {
      quoted = was_quoted = true;
      ++i;
      continue;
    }
    if (c == ',') {
      fields->push_back(f);
      f.clear();
      was_quoted = false;
      ++i;
      col = i - line_start + 1;
      cols->push_back(col);
      continue;
    }
    if (c == '\n' || (c == '\r' && i + 1 < s.size() && s[i + 1] == '\n')) {
      fields->push_back(f);
      i += c == '\r' ? 2 : 1;
      break;
    }
    if (was_quoted)
      return data_error(where_prefix + ":" + std::to_string(line) + ":" + std::to_string(i - line_start + 1) +
                        ": text after a closing quote");
    f += c;
    ++i;
  }
  *pos = i;
  return Status::ok_status();
}

std::string quote(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string o = "\"";
  for (char c : s) {
    if (c == '"') o += '"';
    o += c;
  }
  return o + "\"";
}

}  // namespace

Result<LatentsTable> parse_latents_csv(const std::string& text, const std::string& name) {
  LatentsTable t;
  size_t pos = 0, line = 1, extra = 0;
  std::vector<std::string> f;
  std::vector<size_t> cols;
  ROLD_RETURN_IF_ERROR(split_record(text, &pos, name, line, &f, &cols, &extra));
  auto where = [&](size_t ln, size_t col) { return name + ":" + std::to_string(ln) + ":" + std::to_string(col) + ": "; };
  if (f.size() < 6) return data_error(where(1, 1) + "header needs subset,episode,step,skill,instruction,z0,...");
  for (size_t k = 0; k < 5; ++k)
    if (f[k] != kFixed[k]) return data_error(where(1, cols[k]) + "expected column '" + kFixed[k] + "', got '" + f[k] + "'");
  t.dim = f.size() - 5;
  for (size_t k = 0; k < t.dim; ++k)
    if (f[5 + k] != "z" + std::to_string(k))
      return data_error(where(1, cols[5 + k]) + "expected column 'z" + std::to_string(k) + "', got '" + f[5 + k] + "'");
  line += 1 + extra;
  while (pos < text.size()) {
    size_t this_line = line;
    ROLD_RETURN_IF_ERROR(split_record(text, &pos, name, this_line, &f, &cols, &extra));
    line += 1 + extra;
    if (f.size() == 1 && f[0].empty()) continue;  // blank line
    if (f.size() != 5 + t.dim)
      return data_error(where(this_line, cols.back()) + "expected " + std::to_string(5 + t.dim) + " fields, got " +
                        std::to_string(f.size()));
    uint64_t ep = 0;
    uint32_t st = 0;
    auto r1 = std::from_chars(f[1].data(), f[1].data() + f[1].size(), ep);
    if (f[1].empty() || r1.ec != std::errc() || r1.ptr != f[1].data() + f[1].size())
      return data_error(where(this_line, cols[1]) + "episode '" + f[1] + "' is not an unsigned integer");
    auto r2 = std::from_chars(f[2].data(), f[2].data() + f[2].size(), st);
    if (f[2].empty() || r2.ec != std::errc() || r2.ptr != f[2].data() + f[2].size())
      return data_error(where(this_line, cols[2]) + "step '" + f[2] + "' is not an unsigned integer");
    t.subset.push_back(f[0]);
    t.episode.push_back(ep);
    t.step.push_back(st);
    t.skill.push_back(f[3]);
    t.instruction.push_back(f[4]);
    for (size_t k = 0; k < t.dim; ++k) {
      const std::string& v = f[5 + k];
      char* end = nullptr;
      float x = v.empty() ? 0.0f : std::strtof(v.c_str(), &end);
      if (v.empty() || end != v.c_str() + v.size())
        return data_error(where(this_line, cols[5 + k]) + "z" + std::to_string(k) + " '" + v + "' is not a number");
      if (!std::isfinite(x)) return data_error(where(this_line, cols[5 + k]) + "z" + std::to_string(k) + " is not finite");
      t.z.push_back(x);
    }
  }
  if (t.rows() == 0) return data_error(name + ": no rows after the header");
  return t;
}

Result<LatentsTable> read_latents_csv(const std::string& path) {
  ROLD_ASSIGN_OR_RETURN(std::string text, shards::read_file(path));
  return parse_latents_csv(text, path);
}

std::string format_latents_csv(const LatentsTable& t) {
  std::string s = "subset,episode,step,skill,instruction";
  for (size_t k = 0; k < t.dim; ++k) s += ",z" + std::to_string(k);
  s += "\n";
  char buf[32];
  for (size_t i = 0; i < t.rows(); ++i) {
    s += quote(t.subset[i]) + "," + std::to_string(t.episode[i]) + "," + std::to_string(t.step[i]) + "," +
         quote(t.skill[i]) + "," + quote(t.instruction[i]);
    for (size_t k = 0; k < t.dim; ++k) {
      std::snprintf(buf, sizeof buf, ",%.9g", t.z[i * t.dim + k]);
      s += buf;
    }
    s += "\n";
  }
  return s;
}

}  // namespace rold::tsne
