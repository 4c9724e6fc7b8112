// rold merge: inputs ingested separately, merged, against the same inputs ingested in one run;
// a subset in two inputs; every bad input refused with nothing written.
#include "rold/ingest/merge.h"

#include <filesystem>
#include <fstream>
#include <map>

#include <gtest/gtest.h>

#include "commit.h"
#include "ingest/oxe_fixture.h"
#include "rold/ingest/pipeline.h"
#include "rold/ingest/registry.h"
#include "rold/shards/file_io.h"
#include "rold/shards/manifest.h"
#include "rold/shards/reader.h"
#include "rold/shards/verify.h"
#include "shards/testing.h"
#include "state.h"

namespace rold::ingest {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using testing::DictFamily;
using testing::FlatFamily;

const char* kRegistry = testing::kToyRegistry;

void write_dict(const std::string& input) {
  DictFamily dict;
  dict.damage = [](int e, std::vector<float>* wv) {
    if (e == 3) (*wv)[3] = NAN;  // step 1, dx: a dropped episode, so the counts have drops to merge
  };
  testing::write_dataset(input, "toy_dict", dict, 5, [](int e) { return e == 4 ? 2 : 3 + e; });
}
void write_flat(const std::string& input) {
  testing::write_dataset(input, "toy_flat", FlatFamily{}, 4, [](int e) { return 4 + e; }, 1);
}

// Input X holds toy_dict, input Y toy_flat, input XY both (the same datasets, byte for byte).
struct Fixture {
  std::string root, registry;
  explicit Fixture(const std::string& name) {
    root = testing::fresh_dir(name);
    write_dict(root + "/in_x");
    write_flat(root + "/in_y");
    write_dict(root + "/in_xy");
    write_flat(root + "/in_xy");
    registry = root + "/registry.yaml";
    std::ofstream(registry) << kRegistry;
  }
  ~Fixture() { fs::remove_all(root); }
  std::string ingest(const std::string& input, const std::string& out, int image_size = 0) const {
    IngestOptions o{.registry = registry, .input = root + "/" + input, .output = root + "/" + out, .workers = 2};
    o.image_size = image_size;
    auto r = run_ingest(o);
    EXPECT_TRUE(r.ok()) << r.status().to_string();
    return o.output;
  }
  Result<json> merge(const std::vector<std::string>& inputs, const std::string& out) const {
    MergeOptions o;
    for (const auto& i : inputs) o.inputs.push_back(root + "/" + i);
    o.output = root + "/" + out;
    return merge_shard_sets(o);
  }
};

std::map<std::string, std::string> shard_files(const std::string& dir) {
  std::map<std::string, std::string> out;
  for (const auto& [rel, bytes] : shards::testing::files_under(dir))
    if (rel.ends_with(".tfrecord") || rel.ends_with(".index")) out[rel] = bytes;
  return out;
}

shards::Manifest manifest_of(const std::string& dir) {
  auto m = shards::parse_manifest(*shards::read_file(dir + "/manifest.json"), dir);
  EXPECT_TRUE(m.ok()) << m.status().to_string();
  return m.ok() ? *m : shards::Manifest{};
}

// The resume state a shard set's ingest section names.
IngestState state_of(const std::string& dir) {
  shards::Manifest m = manifest_of(dir);
  const std::string rel = m.subsets.begin()->second.sections["ingest"]["state"].get<std::string>();
  auto st = IngestState::parse(*shards::read_file(dir + "/" + rel));
  EXPECT_TRUE(st.ok()) << st.status().to_string();
  return st.ok() ? *st : IngestState{};
}

TEST(Merge, TwoInputsGiveTheShardSetOfOneRun) {
  Fixture f("merge_equal");
  const std::string x = f.ingest("in_x", "x"), y = f.ingest("in_y", "y"), xy = f.ingest("in_xy", "xy");
  auto report = f.merge({"x", "y"}, "c");
  ASSERT_TRUE(report.ok()) << report.status().to_string();
  const std::string c = f.root + "/c";

  // Disjoint subsets: every shard and index file is the one run's, under the same name.
  auto one_run = shard_files(xy), merged = shard_files(c);
  EXPECT_EQ(merged.size(), 2u * (1 + 4));
  EXPECT_TRUE(merged == one_run);
  // The statistics (with their sketches) and counts, the normalization and the filter report:
  // the one run's.
  IngestState sc = state_of(c), sxy = state_of(xy);
  ASSERT_EQ(sc.subsets.size(), 2u);
  for (const char* name : {"toy_dict", "toy_flat"}) {
    EXPECT_EQ(sc.subsets.at(name).stats.to_json(), sxy.subsets.at(name).stats.to_json()) << name;
    EXPECT_EQ(sc.subsets.at(name).counts.to_json(false), sxy.subsets.at(name).counts.to_json(false)) << name;
  }
  shards::Manifest mc = manifest_of(c), mxy = manifest_of(xy);
  ASSERT_EQ(mc.subsets.size(), 3u);
  for (const char* name : {"toy_dict", "toy_flat", "toy_nav"}) {
    const json &a = mc.subsets.at(name).sections, &b = mxy.subsets.at(name).sections;
    EXPECT_EQ(a.value("normalization", json()), b.value("normalization", json())) << name;
    EXPECT_EQ(a["filter_report"], b["filter_report"]) << name;
    // What may differ: the ingest section's fingerprint, units and state file (C's own).
    EXPECT_EQ(a["ingest"]["image_size"], 32);
    EXPECT_EQ(a["ingest"]["complete"], true);
    EXPECT_EQ(a["ingest"]["units_total"], 1 + 4);
    EXPECT_NE(a["ingest"]["fingerprint"], b["ingest"]["fingerprint"]);
    EXPECT_EQ(mc.subsets.at(name).schema, mxy.subsets.at(name).schema) << name;
  }
  EXPECT_EQ(mc.subsets.at("toy_nav").sections["filter_report"]["excluded"], true);
  EXPECT_TRUE(shards::verify_shard_set(c).ok());
  // The report: the ingest's subsets and totals, and where they come from.
  EXPECT_EQ((*report)["merged_from"], json::array({x, y}));
  EXPECT_EQ((*report)["subsets"]["toy_dict"]["episodes_out"], 3);
  EXPECT_EQ((*report)["subsets"]["toy_flat"]["episodes_out"], 4);
  EXPECT_EQ((*report)["totals"]["episodes_out"], 7);
  EXPECT_EQ((*report)["totals"]["shards_copied"], 5);
  EXPECT_EQ(json::parse(*shards::read_file(c + "/report.json")), *report);
  EXPECT_FALSE(fs::exists(c + "/.rold.lock"));

  // The merged set merges again (its own state holds the statistics): with an ingest of X
  // once more, toy_dict is in both.
  f.ingest("in_x", "x2");
  auto again = f.merge({"c", "x2"}, "d");
  ASSERT_TRUE(again.ok()) << again.status().to_string();
  EXPECT_EQ((*again)["subsets"]["toy_dict"]["episodes_out"], 6);
  EXPECT_TRUE(shards::verify_shard_set(f.root + "/d").ok());
}

TEST(Merge, ASubsetInTwoInputsHasItsStatisticsMergedAndTheIngestsDerivation) {
  Fixture f("merge_shared");
  const std::string x = f.ingest("in_x", "x"), x2 = f.ingest("in_x", "x2");
  auto report = f.merge({"x", "x2"}, "c");
  ASSERT_TRUE(report.ok()) << report.status().to_string();
  const std::string c = f.root + "/c";
  shards::Manifest m = manifest_of(c), mx = manifest_of(x);
  const shards::SubsetInfo& d = m.subsets.at("toy_dict");
  EXPECT_EQ(d.episodes, 2 * mx.subsets.at("toy_dict").episodes);
  ASSERT_EQ(d.shards.size(), 2u);
  EXPECT_EQ(d.shards[0].file, "toy_dict/shard-00000.tfrecord");
  EXPECT_EQ(d.shards[1].file, "toy_dict/shard-00001.tfrecord");
  const std::string shard = *shards::read_file(x + "/toy_dict/shard-00000.tfrecord");
  EXPECT_EQ(*shards::read_file(c + "/toy_dict/shard-00000.tfrecord"), shard);
  EXPECT_EQ(*shards::read_file(c + "/toy_dict/shard-00001.tfrecord"), shard);  // x2's copy

  // The statistics are X's merged with X2's, not recomputed; the sections are what the
  // ingest derives from them.
  IngestState sx = state_of(x), sc = state_of(c);
  normalize::ActionStats expect = sx.subsets.at("toy_dict").stats;
  expect.merge(state_of(x2).subsets.at("toy_dict").stats);
  EXPECT_EQ(sc.subsets.at("toy_dict").stats.to_json(), expect.to_json());
  EXPECT_EQ(sc.subsets.at("toy_dict").stats.dim(0).count, 2 * sx.subsets.at("toy_dict").stats.dim(0).count);
  normalize::EpisodeCounts counts = sx.subsets.at("toy_dict").counts;
  add_counts(&counts, sx.subsets.at("toy_dict").counts);
  auto reg = parse_registry(kRegistry, f.registry);
  ASSERT_TRUE(reg.ok());
  const normalize::FilterReport& fx =
      *normalize::SubsetSections::from_json(mx.subsets.at("toy_dict").sections)->filter_report;
  FinalSections want = final_sections(*reg->find("toy_dict"), reg->defaults, expect, counts, 2 * fx.source_episodes,
                                      fx.source, nullptr, true);
  EXPECT_EQ(d.sections["normalization"], want.normalization->to_json());
  EXPECT_EQ(d.sections["filter_report"], want.filter_report.to_json());
  const json& fr = d.sections["filter_report"];
  EXPECT_EQ(fr["episodes_in"], 10);
  EXPECT_EQ(fr["episodes_out"], 6);
  EXPECT_EQ(fr["drops"], json({{"non_finite_action", 2}, {"too_short", 2}}));
  EXPECT_EQ(fr["examples"].size(), 4u);
  EXPECT_EQ(fr["source_episodes"], 10);
  EXPECT_TRUE(shards::verify_shard_set(c).ok());
}

// Every refusal: the error names the file or both inputs, and no output is left.
TEST(Merge, BadInputsAreRefusedAndNothingIsWritten) {
  Fixture f("merge_bad");
  const std::string x = f.ingest("in_x", "x"), y = f.ingest("in_y", "y");
  const std::string out = f.root + "/c";
  auto refused = [&](const std::vector<std::string>& inputs, StatusCode code, const std::string& text,
                     const std::string& file) {
    auto r = f.merge(inputs, "c");
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), code) << r.status().to_string();
    EXPECT_NE(r.status().to_string().find(text), std::string::npos) << r.status().to_string();
    EXPECT_EQ(r.status().file(), file) << r.status().to_string();
    EXPECT_FALSE(fs::exists(out));
  };

  // No manifest.
  fs::create_directories(f.root + "/empty");
  refused({"x", "empty"}, StatusCode::kNotFound, "no manifest.json: not a shard set", f.root + "/empty/manifest.json");

  // A hand-edited manifest (its seal no longer holds).
  fs::copy(x, f.root + "/edited", fs::copy_options::recursive);
  {
    std::string text = *shards::read_file(x + "/manifest.json");
    const size_t at = text.find("\"episodes\": 3");
    ASSERT_NE(at, std::string::npos);
    text.replace(at, 13, "\"episodes\": 4");
    shards::testing::spit(f.root + "/edited/manifest.json", text);
  }
  refused({"edited", "y"}, StatusCode::kDataLoss, "manifest_crc32c", f.root + "/edited/manifest.json");

  // A shard whose bytes are not the ones its manifest entry names: found while copying,
  // after other files were written; the output is removed again.
  fs::copy(y, f.root + "/damaged", fs::copy_options::recursive);
  {
    const std::string p = f.root + "/damaged/toy_flat/shard-00002.tfrecord";
    std::string bytes = *shards::read_file(p);
    bytes[bytes.size() / 2] ^= 0x20;
    shards::testing::spit(p, bytes);
  }
  refused({"x", "damaged"}, StatusCode::kDataError, "shard does not match its manifest entry",
          f.root + "/damaged/toy_flat/shard-00002.tfrecord");

  // The same subset ingested with another image size: both inputs named.
  const std::string x16 = f.ingest("in_x", "x16", 16);
  auto r = f.merge({"x", "x16"}, "c");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataError);
  EXPECT_NE(r.status().message().find("subset 'toy_dict' was ingested with other settings in " + x + " and " + x16 +
                                      " (image_size 32 vs 16)"),
            std::string::npos)
      << r.status().to_string();
  EXPECT_EQ(r.status().key(), "subsets.toy_dict.sections.ingest");
  EXPECT_FALSE(fs::exists(out));

  // An incomplete ingest.
  IngestOptions part{.registry = f.registry, .input = f.root + "/in_y", .output = f.root + "/part", .workers = 1};
  part.stop_after_units = 1;
  ASSERT_TRUE(run_ingest(part).ok());
  refused({"x", "part"}, StatusCode::kDataError, "an incomplete ingest (1 of 4 units)", f.root + "/part/manifest.json");

  // The resume state gone.
  fs::copy(x, f.root + "/stateless", fs::copy_options::recursive);
  fs::remove_all(f.root + "/stateless/ingest-state");
  refused({"stateless", "y"}, StatusCode::kNotFound, "", f.root + "/stateless/ingest-state/state-1.json");

  // A registry that does not give back what the ingest derived.
  {
    std::string text = kRegistry;
    text.replace(text.find("  jpeg_quality: 90\n"), 0, "  low_quantile: 0.2\n");
    shards::testing::spit(f.root + "/other.yaml", text);
    MergeOptions o{.inputs = {x, y}, .output = out, .registry = f.root + "/other.yaml"};
    auto rr = merge_shard_sets(o);
    ASSERT_FALSE(rr.ok());
    EXPECT_NE(rr.status().message().find("the registry does not give back the normalization and filter report"),
              std::string::npos)
        << rr.status().to_string();
    EXPECT_FALSE(fs::exists(out));
  }

  // An output that exists, even empty, is left as it was.
  fs::create_directories(out);
  shards::testing::spit(out + "/keep.txt", "mine");
  auto e = f.merge({"x", "y"}, "c");
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(e.status().file(), out);
  EXPECT_EQ(shards::testing::files_under(out), (std::map<std::string, std::string>{{"keep.txt", "mine"}}));
  fs::remove_all(out);

  // One input, or the same one twice.
  auto one = f.merge({"x"}, "c");
  EXPECT_EQ(one.status().code(), StatusCode::kInvalidArgument);
  auto twice = f.merge({"x", "x"}, "c");
  EXPECT_EQ(twice.status().code(), StatusCode::kInvalidArgument);
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace
}  // namespace rold::ingest
