// The manifest sections: each struct writes exactly the fields the ingest has always
// written (readers in other languages parse them), reads them back unchanged, takes defaults
// for missing fields and names the section and field of one of the wrong type.
#include "rold/normalize/sections.h"

#include <gtest/gtest.h>

namespace rold::normalize {
namespace {

using json = nlohmann::json;

std::vector<std::string> keys(const json& j) {
  std::vector<std::string> k;
  for (auto it = j.begin(); it != j.end(); ++it) k.push_back(it.key());
  return k;
}

TEST(Sections, IngestSectionRoundTripsAndRebuildsTheSettings) {
  IngestSection s;
  s.fingerprint = "0a1b2c3d";
  s.units_done = 3;
  s.units_total = 5;
  s.state = "ingest-state/state-3.json";
  s.image_encoder = "builtin-cnn:seed=7";
  s.text_encoder = "hashed-ngrams:dim=64";
  s.image_size = 96;
  s.jpeg_quality = 80;
  s.registry = "configs/robomimic.yaml";
  const json j = s.to_json();
  EXPECT_EQ(keys(j), (std::vector<std::string>{"complete", "fingerprint", "image_encoder", "image_size", "jpeg_quality",
                                               "registry", "state", "text_encoder", "units_done", "units_total"}));
  auto back = IngestSection::from_json(json::parse(j.dump()));
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  EXPECT_EQ(back->to_json(), j);
  auto o = back->observation();
  ASSERT_TRUE(o.ok()) << o.status().to_string();
  EXPECT_EQ(o->image_encoder, "builtin:7");
  EXPECT_EQ(o->text_encoder, "hashed:64");
  EXPECT_EQ(o->image_size, 96);
  EXPECT_FALSE(o->keep_jpeg);
  s.image_encoder = "resnet34";
  EXPECT_FALSE(s.observation().ok());
}

TEST(Sections, FilterReportShapesAreTheIngestsOwn) {
  FilterReport registry;
  registry.kind = FilterReport::Kind::kExcludedByRegistry;
  registry.excluded = true;
  registry.exclude_kind = "navigation";
  registry.reason = "a mobile base";
  registry.counts.episodes_in = 12;
  EXPECT_EQ(registry.to_json(), json({{"excluded", true},
                                      {"exclude_kind", "navigation"},
                                      {"reason", "a mobile base"},
                                      {"episodes_in", 12},
                                      {"episodes_out", 0}}));
  FilterReport missing;
  missing.kind = FilterReport::Kind::kMissingInput;
  EXPECT_EQ(missing.to_json(),
            json({{"excluded", false}, {"status", "missing_input"}, {"episodes_in", 0}, {"episodes_out", 0}}));

  FilterReport ing;
  ing.counts.episodes_in = 10;
  ing.counts.episodes_out = 8;
  ing.counts.drops["too_short"] = 2;
  DropExample ex;
  ex.file = "a/b.tfrecord";
  ex.offset = 123;
  ex.episode_index = 4;
  ex.reason = "too_short";
  ex.message = "3 steps < min_steps 8";
  ing.counts.examples.push_back(ex);
  DropExample read_error;
  read_error.file = "a/c.tfrecord";
  read_error.reason = "corrupt_record";
  read_error.message = "bad crc";
  read_error.key = "steps/action";
  read_error.episodes_lost = 5;
  ing.counts.examples.push_back(read_error);
  ing.counts.seconds = 1.5;
  ing.excluded = true;
  ing.exclude_kind = "quality";
  ing.reason = "bad episode share";
  ing.source_episodes = 10;
  ing.bad_episode_share = 0.2;
  ing.clipped_share = {0.01, 0, 0, 0, 0, 0, 0.5};
  ing.source = "toy/1.0.0";
  ing.lost_episodes = 5;
  MaskedDim droll;
  droll.dim = 3;
  droll.name = "droll";
  droll.count = 40;
  ing.masked_dims.push_back(droll);
  MaskedDim dz;
  dz.dim = 2;
  dz.name = "dz";
  dz.value = 0.25;
  dz.constant = false;
  dz.min = 0.2;
  dz.max = 0.3;
  dz.count = 40;
  ing.masked_dims.push_back(dz);
  const json j = ing.to_json();
  EXPECT_EQ(j["lost_episodes"], 5);
  EXPECT_EQ(j["masked_dims"], json::array({{{"dim", 3},
                                            {"name", "droll"},
                                            {"value", 0.0},
                                            {"constant", true},
                                            {"min", 0.0},
                                            {"max", 0.0},
                                            {"count", 40}},
                                           {{"dim", 2},
                                            {"name", "dz"},
                                            {"value", 0.25},
                                            {"constant", false},
                                            {"min", 0.2},
                                            {"max", 0.3},
                                            {"count", 40}}}));
  EXPECT_FALSE(j.contains("seconds"));
  EXPECT_EQ(ing.to_json(true)["seconds"], 1.5);
  EXPECT_EQ(j["examples"][0], json({{"file", "a/b.tfrecord"},
                                    {"offset", 123},
                                    {"episode_index", 4},
                                    {"reason", "too_short"},
                                    {"message", "3 steps < min_steps 8"}}));
  EXPECT_EQ(j["examples"][1], json({{"file", "a/c.tfrecord"},
                                    {"offset", 0},
                                    {"reason", "corrupt_record"},
                                    {"message", "bad crc"},
                                    {"key", "steps/action"},
                                    {"episodes_lost", 5}}));
  for (const FilterReport* r : {&registry, &missing, &ing}) {
    auto back = FilterReport::from_json(json::parse(r->to_json(true).dump()));
    ASSERT_TRUE(back.ok()) << back.status().to_string();
    EXPECT_EQ(back->kind, r->kind);
    EXPECT_EQ(back->to_json(true), r->to_json(true));
  }
}

TEST(Sections, NormalizationSectionCarriesTheMapping) {
  NormalizationSection ns;
  ns.normalization.mode = "downstream";
  MappingRecord m;
  m.action_keys = {"actions"};
  for (int d = 0; d < kActionDim; ++d) m.mapping.index[d] = d;
  m.mapping.rotation = RotationRepr::kEuler;
  m.mapping.gripper.kind = GripperConvention::Kind::kContinuous;
  m.mapping.gripper.low = -1;
  m.mapping.gripper.high = 1;
  EXPECT_TRUE(m.is_identity());
  ns.mapping = m;
  ns.views = {"agentview", "wrist"};
  ns.canonical_view = "agentview";
  const json j = ns.to_json();
  EXPECT_EQ(j["mapping"]["rotation"], "euler");
  EXPECT_EQ(j["mapping"]["gripper"]["range"], json({-1.0, 1.0}));
  EXPECT_EQ(j["mapping"]["mask"], json({1, 1, 1, 1, 1, 1, 1}));
  EXPECT_EQ(j["dims"].size(), 7u);
  auto back = NormalizationSection::from_json(json::parse(j.dump()));
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  EXPECT_EQ(back->to_json(), j);
  EXPECT_TRUE(back->mapping->is_identity());

  MappingRecord scaled = m;
  scaled.mapping.scale[2] = 0.001;
  EXPECT_FALSE(scaled.is_identity());
  MappingRecord absolute = m;
  absolute.mapping.absolute = true;
  EXPECT_FALSE(absolute.is_identity());
  MappingRecord open_positive = m;
  open_positive.mapping.gripper.close_is_positive = false;
  EXPECT_FALSE(open_positive.is_identity());
  // One scale factor for every slot is read as such.
  json one = m.to_json();
  one["scale"] = 2.0;
  auto r = MappingRecord::from_json(one);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->mapping.scale[5], 2.0);
}

TEST(Sections, MissingFieldsTakeDefaultsWrongTypesAreNamed) {
  auto partial = SubsetSections::from_json({{"filter_report", {{"excluded", false}}}});
  ASSERT_TRUE(partial.ok()) << partial.status().to_string();
  EXPECT_FALSE(partial->excluded());
  EXPECT_FALSE(partial->ingest.has_value());
  auto excluded = SubsetSections::from_json(
      {{"filter_report", {{"excluded", true}, {"exclude_kind", "navigation"}, {"exclude_reason", "no arm"}}}});
  ASSERT_TRUE(excluded.ok());
  EXPECT_TRUE(excluded->excluded());
  EXPECT_EQ(excluded->filter_report->reason, "no arm");

  auto bad = SubsetSections::from_json({{"filter_report", {{"excluded", "navigation"}}}});
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kDataError);
  EXPECT_EQ(bad.status().key(), "sections.filter_report.excluded");
  EXPECT_EQ(bad.status().message(), "expected true or false, got \"navigation\"");

  auto bad_example = SubsetSections::from_json(
      {{"filter_report", {{"drops", json::object()}, {"examples", {{{"file", "x"}, {"offset", -3}}}}}}});
  ASSERT_FALSE(bad_example.ok());
  EXPECT_EQ(bad_example.status().key(), "sections.filter_report.examples[0].offset");
  auto bad_masked = SubsetSections::from_json({{"filter_report", {{"masked_dims", {{{"dim", "droll"}}}}}}});
  ASSERT_FALSE(bad_masked.ok());
  EXPECT_EQ(bad_masked.status().key(), "sections.filter_report.masked_dims[0].dim");
  auto bad_lost = SubsetSections::from_json({{"filter_report", {{"lost_episodes", -1}}}});
  ASSERT_FALSE(bad_lost.ok());
  EXPECT_EQ(bad_lost.status().key(), "sections.filter_report.lost_episodes");

  auto bad_norm = SubsetSections::from_json({{"normalization", {{"mode", "pretrain"}}}});
  ASSERT_FALSE(bad_norm.ok());
  EXPECT_EQ(bad_norm.status().key(), "sections.normalization");

  auto bad_gripper = SubsetSections::from_json(
      {{"normalization", NormalizationSection().to_json()}, {"ingest", {{"units_done", -1}}}});
  ASSERT_FALSE(bad_gripper.ok());
  EXPECT_EQ(bad_gripper.status().key(), "sections.ingest.units_done");

  json mapping = MappingRecord().to_json();
  mapping["gripper"]["kind"] = "sticky";
  json norm = NormalizationSection().to_json();
  norm["mapping"] = mapping;
  auto bad_kind = SubsetSections::from_json({{"normalization", norm}});
  ASSERT_FALSE(bad_kind.ok());
  EXPECT_EQ(bad_kind.status().key(), "sections.normalization.mapping.gripper.kind");
}

TEST(Sections, RobomimicSectionKeepsTheFilesMetadata) {
  RobomimicSection r;
  r.env_args = {{"env_name", "Lift"}, {"env_kwargs", {{"control_freq", 20}}}};
  r.masks["train"] = {"demo_0", "demo_10"};
  auto back = RobomimicSection::from_json(json::parse(r.to_json().dump()));
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->to_json(), r.to_json());
  EXPECT_EQ(back->masks.at("train")[1], "demo_10");
}

}  // namespace
}  // namespace rold::normalize
