// trainer/src/checkpoint_dir.cc: names, pointer files, the write protocol, the checks with the
// reason each rejection gives, resolve_model_path, and the search under a root.
#include "rold/trainer/checkpoint_dir.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "rold/shards/crc32c.h"
#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"
#include "shards/testing.h"
#include "rold/shards/safetensors.h"

namespace rold::trainer {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using shards::testing::ScratchDir;
using shards::testing::slurp;
using shards::testing::spit;

// Any small model: these tests look at files, not at weights.
ModelConfig tiny() {
  ModelConfig c = ModelConfig::preset_config("tiny", ModelKind::kAta).value();
  c.d = c.F = 16;
  c.T = 8;
  c.enc_layers = c.cond_layers = c.dec_layers = 1;
  return c;
}

// <run>/step-<step> written by the protocol: model (and optimizer-like extra file when asked),
// state.json listing them.
std::string write_checkpoint(const std::string& run, int64_t step, bool with_extra = false) {
  auto tmp = begin_checkpoint(run, step);
  EXPECT_TRUE(tmp.ok()) << tmp.status().to_string();
  auto m = Model<float>::create(tiny(), 3).value();
  EXPECT_TRUE(save_model(*tmp + "/" + kModelFile, *m).ok());
  std::vector<std::string> files = {kModelFile};
  if (with_extra) {
    EXPECT_TRUE(shards::write_file_atomic(*tmp + "/" + kOptimizerFile, "optimizer bytes").ok());
    files.push_back(kOptimizerFile);
  }
  EXPECT_TRUE(write_checkpoint_state(*tmp, {{"step", step}, {"val_loss", 0.5}}, files).ok());
  auto dir = commit_checkpoint(run, step);
  EXPECT_TRUE(dir.ok()) << dir.status().to_string();
  return dir.ok() ? *dir : "";
}

void flip_middle_byte(const std::string& path) {
  std::string b = slurp(path);
  b[b.size() / 2] ^= 0x40;
  spit(path, b);
}

// A safetensors file whose header is not JSON.
std::string bad_header_file() {
  const std::string header = "{not json}      ";  // 16 bytes
  std::string out(8, '\0');
  out[0] = char(header.size());
  return out + header;
}

TEST(CheckpointDir, Names) {
  EXPECT_EQ(checkpoint_name(0), "step-0000000");
  EXPECT_EQ(checkpoint_name(42), "step-0000042");
  EXPECT_EQ(checkpoint_name(12345678), "step-12345678");
  EXPECT_EQ(best_pointer_name(ModelKind::kAta), "best-ata");
  EXPECT_EQ(best_pointer_name(ModelKind::kLpg), "best-lpg");
}

TEST(CheckpointDir, ListsStepDirectoriesOldestFirst) {
  ScratchDir d;
  for (const char* n : {"step-0000010", "step-0000003", "step-x", "step-", ".tmp-step-0000020", "other"})
    fs::create_directories(d / n);
  spit(d / "step-0000005", "a file, not a directory");
  auto dirs = list_step_dirs(d.path());
  ASSERT_EQ(dirs.size(), 2u);
  EXPECT_EQ(dirs[0], std::make_pair(int64_t(3), d / "step-0000003"));
  EXPECT_EQ(dirs[1], std::make_pair(int64_t(10), d / "step-0000010"));
  EXPECT_TRUE(list_step_dirs(d / "nothing").empty());
}

TEST(CheckpointDir, PointerFiles) {
  ScratchDir d;
  ASSERT_TRUE(write_pointer(d.path(), kLatestPointer, "step-0000010").ok());
  EXPECT_EQ(slurp(d / "latest"), "step-0000010\n");
  EXPECT_EQ(read_pointer(d / "latest"), "step-0000010");
  spit(d / "best-lpg", "step-0000004 \r\n");
  EXPECT_EQ(read_pointer(d / "best-lpg"), "step-0000004");
  EXPECT_EQ(read_pointer(d / "best-ata"), "");
}

TEST(CheckpointDir, WriteProtocol) {
  ScratchDir d;
  const std::string run = d.path();
  // A leftover of an earlier session under the temporary name is replaced.
  fs::create_directories(run + "/.tmp-step-0000007");
  spit(run + "/.tmp-step-0000007/stale", "x");
  auto tmp = begin_checkpoint(run, 7);
  ASSERT_TRUE(tmp.ok()) << tmp.status().to_string();
  EXPECT_EQ(*tmp, run + "/.tmp-step-0000007");
  EXPECT_TRUE(fs::is_empty(*tmp));
  spit(*tmp + "/model.safetensors", "weights");
  ASSERT_TRUE(write_checkpoint_state(*tmp, {{"step", 7}, {"phase", "ata"}}, {kModelFile}).ok());
  const json want = {{"step", 7},
                     {"phase", "ata"},
                     {"files", {{"model.safetensors", {{"bytes", 7}, {"crc32c", shards::crc32c("weights")}}}}}};
  EXPECT_EQ(slurp(*tmp + "/state.json"), want.dump(2) + "\n");
  // An abandoned checkpoint of the same step is replaced by the new one.
  fs::create_directories(run + "/step-0000007");
  spit(run + "/step-0000007/old", "x");
  auto dir = commit_checkpoint(run, 7);
  ASSERT_TRUE(dir.ok()) << dir.status().to_string();
  EXPECT_EQ(*dir, run + "/step-0000007");
  EXPECT_FALSE(fs::exists(*tmp));
  EXPECT_FALSE(fs::exists(*dir + "/old"));
  EXPECT_EQ(slurp(*dir + "/model.safetensors"), "weights");
  // A commit without a begun checkpoint names both directories.
  auto none = commit_checkpoint(run, 8);
  ASSERT_FALSE(none.ok());
  EXPECT_NE(none.status().message().find("cannot rename " + run + "/.tmp-step-0000008 to " + run + "/step-0000008"),
            std::string::npos)
      << none.status().to_string();
  fs::create_directories(run + "/.tmp-step-0000009");
  remove_unfinished_checkpoints(run);
  EXPECT_FALSE(fs::exists(run + "/.tmp-step-0000009"));
  EXPECT_TRUE(fs::exists(run + "/step-0000007"));
}

TEST(CheckpointDir, ChecksAndTheirReasons) {
  struct Case {
    const char* name;
    std::function<void(const std::string& dir)> damage;
    std::string reason;  // expected in the message
  };
  const std::vector<Case> cases = {
      {"no state.json", [](const std::string& c) { fs::remove(c + "/state.json"); }, "/state.json: cannot read"},
      {"truncated state.json", [](const std::string& c) { spit(c + "/state.json", "{\"step\": 40, \"fil"); },
       "/state.json: not a checkpoint state (expected an object with step and files)"},
      {"step not an integer", [](const std::string& c) { spit(c + "/state.json", R"({"step": "40", "files": {}})"); },
       "/state.json: not a checkpoint state"},
      {"model not listed", [](const std::string& c) { spit(c + "/state.json", R"({"step": 40, "files": {}})"); },
       "/state.json: lists no model.safetensors"},
      {"model grown by a byte",
       [](const std::string& c) { spit(c + "/model.safetensors", slurp(c + "/model.safetensors") + "x"); },
       "/model.safetensors: "},
      {"model byte flipped", [](const std::string& c) { flip_middle_byte(c + "/model.safetensors"); },
       "/model.safetensors: CRC-32C "},
      {"listed file missing", [](const std::string& c) { fs::remove(c + "/optim.safetensors"); },
       "/optim.safetensors: missing or unreadable"},
      {"listed entry not an object",
       [](const std::string& c) {
         json st = json::parse(slurp(c + "/state.json"));
         st["files"]["optim.safetensors"] = 5;
         spit(c + "/state.json", st.dump());
       },
       "/optim.safetensors: 15 bytes, state.json says null"},
      {"model not safetensors (its size and CRC recorded)",
       [](const std::string& c) {
         spit(c + "/model.safetensors", bad_header_file());
         ASSERT_TRUE(write_checkpoint_state(c, {{"step", 40}}, {kModelFile}).ok());
       },
       "InvalidHeaderDeserialization: header is not a JSON object"},
  };
  ScratchDir d;
  for (const auto& k : cases) {
    SCOPED_TRACE(k.name);
    const std::string run = d / k.name;
    const std::string dir = write_checkpoint(run, 40, /*with_extra=*/true);
    ASSERT_TRUE(check_checkpoint(dir).ok());
    k.damage(dir);
    auto r = check_checkpoint(dir);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kDataError);
    EXPECT_NE(r.status().message().find(k.reason), std::string::npos) << r.status().to_string();
    // The server's view gives the same reason, and it names the file.
    auto s = inspect_checkpoint(dir);
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.status().to_string().find(k.reason), std::string::npos) << s.status().to_string();
    EXPECT_NE(s.status().to_string().find(dir + "/"), std::string::npos) << s.status().to_string();
  }
  // "model grown by a byte" states both sizes.
  const std::string grown = d / "model grown by a byte" + "/step-0000040";
  const auto n = fs::file_size(grown + "/model.safetensors");
  EXPECT_NE(check_checkpoint(grown).status().message().find(std::to_string(n) + " bytes, state.json says " +
                                                            std::to_string(n - 1)),
            std::string::npos);
}

TEST(CheckpointDir, InspectReadsTheConfigAndRejectsABadOne) {
  ScratchDir d;
  const std::string dir = write_checkpoint(d / "run", 12);
  auto s = inspect_checkpoint(dir);
  ASSERT_TRUE(s.ok()) << s.status().to_string();
  EXPECT_EQ(s->info.step, 12);
  EXPECT_EQ(s->info.dir, fs::absolute(dir).lexically_normal().string());
  EXPECT_EQ(s->config.to_json(), tiny().to_json());
  EXPECT_DOUBLE_EQ(s->val_loss, 0.5);
  // val_loss null (no validation at that step): NaN.
  ASSERT_TRUE(write_checkpoint_state(dir, {{"step", 12}, {"val_loss", nullptr}}, {kModelFile}).ok());
  EXPECT_TRUE(std::isnan(inspect_checkpoint(dir)->val_loss));
  // A model file without a config, and one whose config is not valid.
  for (const auto& [config, reason] : std::vector<std::pair<std::string, std::string>>{
           {"", "no model config in __metadata__ (key 'config')"},
           {R"({"kind": "xyz"})", "key 'config': unknown model kind 'xyz' (ata, act, lpg, lpg_regress, dp, lisa)"}}) {
    std::map<std::string, std::string> meta;
    if (!config.empty()) meta["config"] = config;
    const float w = 1;
    ASSERT_TRUE(shards::write_safetensors(dir + "/model.safetensors",
                                  {{"w", "F32", {1}, std::string_view(reinterpret_cast<const char*>(&w), 4)}}, meta)
                    .ok());
    ASSERT_TRUE(write_checkpoint_state(dir, {{"step", 12}}, {kModelFile}).ok());
    ASSERT_TRUE(check_checkpoint(dir).ok()) << "a valid safetensors file";
    auto r = inspect_checkpoint(dir);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().to_string().rfind(dir + "/model.safetensors: ", 0), 0u) << r.status().to_string();
    EXPECT_NE(r.status().to_string().find(reason), std::string::npos) << r.status().to_string();
  }
}

TEST(CheckpointDir, FindsTheNewestGoodCheckpoint) {
  ScratchDir d;
  const std::string run = d / "run";
  write_checkpoint(run, 10);
  const std::string newest = write_checkpoint(run, 20);
  ASSERT_TRUE(write_pointer(run, kLatestPointer, "step-0000020").ok());
  std::vector<std::string> messages;
  EXPECT_EQ(find_checkpoint(run, &messages).value().step, 20);
  EXPECT_TRUE(messages.empty());
  flip_middle_byte(newest + "/model.safetensors");
  EXPECT_EQ(find_checkpoint(run, &messages).value().step, 10);
  ASSERT_EQ(messages.size(), 1u);
  EXPECT_EQ(
      messages[0].rfind("checkpoint " + run + "/step-0000020 rejected: " + newest + "/model.safetensors: CRC-32C", 0),
      0u)
      << messages[0];
  // `latest` naming something that is gone: every step dir is tried, newest first.
  ASSERT_TRUE(write_pointer(run, kLatestPointer, "step-0000099").ok());
  messages.clear();
  EXPECT_EQ(find_checkpoint(run, &messages).value().step, 10);
  ASSERT_EQ(messages.size(), 2u);
  EXPECT_NE(messages[0].find("step-0000099/state.json: cannot read"), std::string::npos) << messages[0];
  auto none = find_checkpoint(d / "empty");
  EXPECT_EQ(none.status().code(), StatusCode::kNotFound);
  EXPECT_EQ(none.status().message(), "no usable checkpoint in " + d / "empty");
}

TEST(CheckpointDir, ResolvesEveryWayOfNamingAModel) {
  ScratchDir d;
  const std::string run = d / "run";
  const std::string old_dir = write_checkpoint(run, 10);
  const std::string dir = write_checkpoint(run, 20);
  ASSERT_TRUE(write_pointer(run, kLatestPointer, "step-0000020").ok());
  ASSERT_TRUE(write_pointer(run, "best-ata", "step-0000010").ok());
  spit(d / "pointer-to-nothing", "step-0000099\n");
  const std::string model = fs::absolute(dir).lexically_normal().string() + "/model.safetensors";
  const std::string old_model = fs::absolute(old_dir).lexically_normal().string() + "/model.safetensors";
  struct Case {
    std::string path, want;
  };
  for (const auto& k : std::vector<Case>{{dir, model},
                                         {run, model},
                                         {run + "/latest", model},
                                         {run + "/best-ata", old_model},
                                         {dir + "/model.safetensors", dir + "/model.safetensors"},
                                         {d / "pointer-to-nothing", d / "pointer-to-nothing"}}) {
    auto got = resolve_model_path(k.path);
    ASSERT_TRUE(got.ok()) << k.path << ": " << got.status().to_string();
    EXPECT_EQ(*got, k.want) << k.path;
  }
  auto missing = resolve_model_path(run + "/nothing");
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_EQ(missing.status().message(), run + "/nothing: no such checkpoint, run directory or model file");
  // A checkpoint (or the one a pointer names) that fails its checks is an error, not a path.
  flip_middle_byte(dir + "/model.safetensors");
  for (const std::string& p : {dir, run + "/latest"}) {
    auto bad = resolve_model_path(p);
    ASSERT_FALSE(bad.ok()) << p;
    EXPECT_NE(bad.status().message().find("CRC-32C"), std::string::npos) << bad.status().to_string();
  }
  EXPECT_EQ(*resolve_model_path(run), old_model) << "the run dir falls back to its previous checkpoint";
}

TEST(CheckpointDir, ListsEveryCandidateUnderARootButHiddenOnes) {
  ScratchDir d;
  const std::string root = d.path();
  const std::string id = write_checkpoint(root + "/run", 1000);
  auto put = [&](const std::string& rel) {  // a candidate: the two files
    fs::create_directories(root + "/" + rel);
    fs::copy_file(id + "/model.safetensors", root + "/" + rel + "/model.safetensors");
    fs::copy_file(id + "/state.json", root + "/" + rel + "/state.json");
  };
  put("run/.tmp-step-0002000");
  put(".hidden/run/step-0000001");
  put("a/b/c/d/e/six");      // six levels below the root: searched
  put("a/b/c/d/e/f/seven");  // seven: not
  fs::create_directories(root + "/only-state");
  spit(root + "/only-state/state.json", "{}");
  fs::create_directory_symlink(id, root + "/link");
  auto dirs = list_checkpoint_dirs(root);
  ASSERT_TRUE(dirs.ok()) << dirs.status().to_string();
  const std::set<std::string> got(dirs->begin(), dirs->end());
  EXPECT_EQ(got, (std::set<std::string>{id, root + "/a/b/c/d/e/six"}));
  auto none = list_checkpoint_dirs(root + "/nothing");
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.status().message().rfind("cannot read " + root + "/nothing: ", 0), 0u) << none.status().to_string();
}

}  // namespace
}  // namespace rold::trainer
