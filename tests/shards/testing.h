// Helpers shared by the shards tests: scratch directories and synthetic shard sets.
#pragma once

#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <map>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "rold/shards/synthetic.h"
#include "rold/shards/writer.h"

namespace rold::shards::testing {

// A fresh directory under the test temp dir, removed at destruction.
class ScratchDir {
 public:
  ScratchDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = std::string(info->test_suite_name()) + "." + info->name();
    for (char& c : name)
      if (c == '/') c = '_';
    path_ = (std::filesystem::temp_directory_path() / ("rold-test-" + std::to_string(::getpid()) + "-" + name)).string();
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() { std::filesystem::remove_all(path_); }
  const std::string& path() const { return path_; }
  std::string operator/(const std::string& rel) const { return path_ + "/" + rel; }

 private:
  std::string path_;
};

// The bytes v holds (each 0..255), for hand-written binary forms.
inline std::string bytes_of(std::initializer_list<int> v) {
  std::string s;
  for (int b : v) s.push_back(static_cast<char>(b));
  return s;
}

inline std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}
inline void spit(const std::string& path, const std::string& data) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(data.data(), static_cast<std::streamsize>(data.size()));
}

// {relative path: bytes} of every file under root, to see that a command left a directory
// as it was.
inline std::map<std::string, std::string> files_under(const std::string& root) {
  namespace fs = std::filesystem;
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file()) out[fs::relative(e.path(), root).string()] = slurp(e.path().string());
  return out;
}

inline SyntheticOptions small_options(const std::string& subset) {
  SyntheticOptions o;
  o.subset = subset;
  o.min_steps = 2;
  o.max_steps = 9;
  o.image_bytes = 40;
  o.feature_dim = 4;
  o.state_dim = 3;
  o.language_embedding_dim = 2;
  return o;
}

// Writes `per_subset` episodes to each subset, ids 0.. in order; shards rotate at
// shard_bytes. Returns the writer's status.
inline Status write_set(const std::string& root, const std::vector<std::string>& subsets, int per_subset,
                        uint64_t shard_bytes = 256ull << 20) {
  WriterOptions wo;
  wo.target_shard_bytes = shard_bytes;
  auto w = ShardSetWriter::create(root, wo);
  if (!w.ok()) return w.status();
  Episode e;
  for (const auto& s : subsets)
    for (int i = 0; i < per_subset; ++i) {
      make_synthetic_episode(static_cast<uint64_t>(i), small_options(s), &e);
      ROLD_RETURN_IF_ERROR((*w)->add(e));
    }
  return (*w)->finish();
}

}  // namespace rold::shards::testing
