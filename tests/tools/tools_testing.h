// Helpers shared by the tests of tools/: scratch paths under $TMPDIR and whole-file reads.
#pragma once

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace rold::testing {

// $TMPDIR, or /tmp without it.
inline std::string tmp_root() {
  const char* t = std::getenv("TMPDIR");
  return t ? t : "/tmp";
}

// Paths <tmp_root>/<prefix>_<name>_<pid> for one test file; fresh: removed if they exist (and
// not created).
struct FreshPaths {
  std::string prefix;
  std::string operator()(const std::string& name) const {
    std::filesystem::path p =
        std::filesystem::path(tmp_root()) / (prefix + "_" + name + "_" + std::to_string(::getpid()));
    std::filesystem::remove_all(p);
    return p.string();
  }
};

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

}  // namespace rold::testing
