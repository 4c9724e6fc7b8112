#include "rold/ingest/robomimic.h"

#include <hdf5.h>

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "ingest/oxe_fixture.h"
#include "ingest/robomimic_fixture.h"
#include "rold/ingest/pipeline.h"
#include "rold/shards/reader.h"

namespace rold::ingest {
namespace {

namespace fs = std::filesystem;

using testing::h5_write_dataset;
using testing::h5_write_int_attr;
using testing::h5_write_mask;
using testing::h5_write_string_attr;

// demo_N has 3 + N steps; actions[t][d] = 0.1 * N + 0.01 * t + 0.001 * d (gripper = +-1);
// a 6x8 RGB image whose red channel is t; robot0_eef_pos = (N, t, 0); with `skill`, each
// demo has the attribute skill = "<skill>_N" (as rold's simulator writes; real files do not).
// With zero_dim, actions[t][zero_dim] = 0 in every demo instead.
void write_robomimic(const std::string& path, const std::vector<int>& demos, const std::string& skill = "",
                     int zero_dim = -1) {
  hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  hid_t data = H5Gcreate2(f, "data", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  h5_write_string_attr(data, "env_args", R"({"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}})");
  for (int n : demos) {
    std::string name = "demo_" + std::to_string(n);
    hid_t g = H5Gcreate2(data, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    hid_t obs = H5Gcreate2(g, "obs", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    hsize_t T = 3 + n;
    std::vector<double> actions, rewards, dones;
    std::vector<float> pos;
    std::vector<uint8_t> img;
    for (hsize_t t = 0; t < T; ++t) {
      for (int d = 0; d < 6; ++d) actions.push_back(d == zero_dim ? 0.0 : 0.1 * n + 0.01 * t + 0.001 * d);
      actions.push_back(t >= 2 ? 1.0 : -1.0);
      rewards.push_back(t + 1 == T);
      dones.push_back(t + 1 == T);
      pos.insert(pos.end(), {static_cast<float>(n), static_cast<float>(t), 0.f});
      for (int p = 0; p < 6 * 8; ++p) img.insert(img.end(), {static_cast<uint8_t>(10 * t), 0, 200});
    }
    h5_write_dataset(g, "actions", H5T_NATIVE_DOUBLE, {T, 7}, actions.data());
    h5_write_dataset(g, "rewards", H5T_NATIVE_DOUBLE, {T}, rewards.data());
    h5_write_dataset(g, "dones", H5T_NATIVE_DOUBLE, {T}, dones.data());
    h5_write_dataset(obs, "robot0_eef_pos", H5T_NATIVE_FLOAT, {T, 3}, pos.data());
    h5_write_dataset(obs, "agentview_image", H5T_NATIVE_UINT8, {T, 6, 8, 3}, img.data());
    h5_write_int_attr(g, "num_samples", static_cast<long long>(T));
    if (!skill.empty()) h5_write_string_attr(g, "skill", skill + "_" + std::to_string(n));
    H5Gclose(obs);
    H5Gclose(g);
  }
  H5Gclose(data);
  hid_t mask = H5Gcreate2(f, "mask", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  h5_write_mask(mask, "train", {"demo_0", "demo_10"});
  h5_write_mask(mask, "valid", {"demo_1"});
  H5Gclose(mask);
  H5Fclose(f);
}

TEST(Robomimic, ReadsDemosMasksAndAttributes) {
  std::string root = testing::fresh_dir("robomimic");
  std::string path = root + "/lift.hdf5";
  write_robomimic(path, {0, 1, 10});
  auto f = RobomimicFile::open(path);
  ASSERT_TRUE(f.ok()) << f.status().to_string();
  EXPECT_EQ((*f)->demos(), (std::vector<std::string>{"demo_0", "demo_1", "demo_10"}));
  EXPECT_EQ((*f)->env_args()["env_name"], "Lift");
  EXPECT_EQ((*f)->masks().at("train"), (std::vector<std::string>{"demo_0", "demo_10"}));
  EXPECT_EQ((*f)->masks().at("valid"), (std::vector<std::string>{"demo_1"}));
  const FeatureLeaf* img = (*f)->features().find("steps/obs/agentview_image");
  ASSERT_NE(img, nullptr);
  EXPECT_EQ(img->kind, FeatureLeaf::Kind::kImage);
  EXPECT_EQ(img->image_format, "raw");
  EXPECT_EQ(img->shape, (std::vector<int64_t>{6, 8, 3}));
  RawEpisode ep;
  ASSERT_TRUE((*f)->read_demo(2, &ep).ok());
  EXPECT_EQ(ep.num_steps, 13);
  EXPECT_EQ(ep.source_index, 10);
  const LeafValue* a = ep.find("steps/actions");
  ASSERT_NE(a, nullptr);
  EXPECT_DOUBLE_EQ(a->numbers[4 * 7 + 2], 0.1 * 10 + 0.01 * 4 + 0.001 * 2);
  EXPECT_EQ(ep.find("steps/obs/robot0_eef_pos")->numbers[3 * 3 + 1], 3.0);
  EXPECT_EQ(static_cast<uint8_t>(ep.find("steps/obs/agentview_image")->bytes[5][0]), 50);
  EXPECT_EQ(ep.skill, "");  // a real robomimic file: no skill attribute
  fs::remove_all(root);
}

TEST(Robomimic, ReadsTheSkillAttributeAndNamesABadOne) {
  std::string root = testing::fresh_dir("robomimic_skill");
  std::string path = root + "/lift.hdf5";
  write_robomimic(path, {0, 1}, "lift");
  {  // demo_1's skill as a number
    hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    hid_t g = H5Gopen2(f, "data/demo_1", H5P_DEFAULT);
    H5Adelete(g, "skill");
    long long v = 7;
    hid_t space = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(g, "skill", H5T_NATIVE_LLONG, space, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, H5T_NATIVE_LLONG, &v);
    H5Aclose(a);
    H5Sclose(space);
    H5Gclose(g);
    H5Fclose(f);
  }
  auto f = RobomimicFile::open(path);
  ASSERT_TRUE(f.ok()) << f.status().to_string();
  RawEpisode ep;
  ASSERT_TRUE((*f)->read_demo(0, &ep).ok());
  EXPECT_EQ(ep.skill, "lift_0");
  Status st = (*f)->read_demo(1, &ep);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.code(), StatusCode::kDataError);
  EXPECT_EQ(st.key(), "data/demo_1/skill");
  EXPECT_EQ(st.message(), "attribute skill is not a string");
  fs::remove_all(root);
}

TEST(Robomimic, Errors) {
  std::string root = testing::fresh_dir("robomimic_bad");
  std::ofstream(root + "/not.hdf5") << "plain text";
  EXPECT_EQ(RobomimicFile::open(root + "/not.hdf5").status().to_string(), root + "/not.hdf5: not a readable HDF5 file");
  hid_t f = H5Fcreate((root + "/empty.hdf5").c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  H5Fclose(f);
  EXPECT_EQ(RobomimicFile::open(root + "/empty.hdf5").status().to_string(),
            root + "/empty.hdf5: key 'data': no /data group (not a robomimic file)");
  fs::remove_all(root);
}

// H5Aread writes an attribute's whole extent, and converts integers by their stored bit
// layout: an attribute read into one value must hold one element of a sane type, or the read
// would write past the value (an array) or read before libhdf5's own buffer (a corrupt
// integer type, a fuzzing find whose value then depended on the heap: a second read of the
// same demo disagreed with the first on another machine).
TEST(Robomimic, AttributesReadIntoOneValueHoldOneElementOfASaneType) {
  std::string root = testing::fresh_dir("robomimic_attr_extent");
  std::string path = root + "/lift.hdf5";
  write_robomimic(path, {0, 1, 2}, "lift");
  {
    hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    auto rewrite = [&](const char* group, const char* name, hid_t type, hsize_t n, const void* values) {
      hid_t g = H5Gopen2(f, group, H5P_DEFAULT);
      H5Adelete(g, name);
      hid_t space = H5Screate_simple(1, &n, nullptr);
      hid_t a = H5Acreate2(g, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
      H5Awrite(a, type, values);
      H5Aclose(a);
      H5Sclose(space);
      H5Gclose(g);
    };
    const long long three[3] = {4, 4, 4};
    rewrite("data/demo_1", "num_samples", H5T_NATIVE_LLONG, 3, three);
    const double steps = 5;
    rewrite("data/demo_2", "num_samples", H5T_NATIVE_DOUBLE, 1, &steps);
    hid_t vlen = H5Tcopy(H5T_C_S1);
    H5Tset_size(vlen, H5T_VARIABLE);
    const char* skills[2] = {"lift_0", "lift_0"};
    rewrite("data/demo_0", "skill", vlen, 2, skills);
    H5Tclose(vlen);
    H5Fclose(f);
  }
  auto f = RobomimicFile::open(path);
  ASSERT_TRUE(f.ok()) << f.status().to_string();
  RawEpisode ep;
  EXPECT_EQ((*f)->read_demo(0, &ep).to_string(),
            path + ": key 'data/demo_0/skill': attribute skill holds 2 elements, expected one");
  EXPECT_EQ((*f)->read_demo(1, &ep).to_string(),
            path + ": key 'data/demo_1/num_samples': attribute num_samples holds 3 elements, expected one");
  EXPECT_EQ((*f)->read_demo(2, &ep).to_string(),
            path + ": key 'data/demo_2/num_samples': num_samples is not an integer of 1 to 8 bytes");

  const std::string bits = root + "/bits.hdf5";  // num_samples' stored type: bits outside its bytes
  const std::string known = std::string(ROLD_TEST_SOURCE_DIR) + "/tests/fuzz/known/";
  fs::copy_file(known + "robomimic-libhdf5-int-conversion-reads-before-buffer", bits);
  auto g = RobomimicFile::open(bits);
  ASSERT_TRUE(g.ok()) << g.status().to_string();
  const Status first = (*g)->read_demo(0, &ep);
  EXPECT_EQ(first.to_string(), bits + ": key 'data/demo_0/num_samples': num_samples is not an integer of 1 to 8 bytes");
  EXPECT_EQ((*g)->read_demo(0, &ep).to_string(), first.to_string());
  fs::remove_all(root);
}

// The child that reads a file first: a good file (and a file HDF5 refuses with an error of
// its own) passes, for the caller to read and report; a file libhdf5 crashes on, or that
// outlives the deadline, is a DataError naming it. The inputs are fuzzing finds
// (tests/fuzz/known/, docs/reliability.md).
TEST(Robomimic, CheckInChildTurnsLibhdf5CrashesAndDeadlinesIntoErrors) {
  std::string root = testing::fresh_dir("robomimic_child");
  const std::string good = root + "/good.hdf5", crash = root + "/crash.hdf5";
  write_robomimic(good, {0, 1, 2});
  EXPECT_TRUE(check_robomimic_file_in_child(good, 30).ok());
  std::ofstream(root + "/not.hdf5") << "plain text";
  EXPECT_TRUE(check_robomimic_file_in_child(root + "/not.hdf5", 30).ok()) << "the read itself reports it";
  fs::copy_file(std::string(ROLD_TEST_SOURCE_DIR) + "/tests/fuzz/known/robomimic-libhdf5-segv-accum-read", crash);
  Status st = check_robomimic_file_in_child(crash, 30);
  EXPECT_EQ(st.code(), StatusCode::kDataError);
  EXPECT_EQ(st.to_string(), crash + ": libhdf5 crashed reading the file (signal 11, Segmentation fault): the file is "
                                    "corrupt; not ingested");
  EXPECT_TRUE(check_robomimic_file_in_child(crash, 0).ok()) << "0: no check";
  const std::string hang = root + "/hang.hdf5";  // libhdf5 loops for ever in its global heap
  fs::copy_file(std::string(ROLD_TEST_SOURCE_DIR) + "/tests/fuzz/known/robomimic-vlen-attribute-global-heap-hang", hang);
  st = check_robomimic_file_in_child(hang, 1.5);
  EXPECT_EQ(st.to_string(), hang + ": libhdf5 did not finish reading the file within 1.5 s (it hangs on some "
                                   "corrupt files): not ingested");
  EXPECT_DOUBLE_EQ(robomimic_check_seconds(80 << 20), 130.0);
  fs::remove_all(root);
}

TEST(Robomimic, DownstreamPipelineKeepsTheActionDistribution) {
  std::string root = testing::fresh_dir("robomimic_pipe");
  fs::create_directories(root + "/in/lift/ph");
  write_robomimic(root + "/in/lift/ph/image.hdf5", {0, 1, 2});
  const std::string lift = R"(
    dataset: lift/ph/image.hdf5
    format: robomimic
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image}
)";
  // lift_ph_plain: the same demos without an instruction (and without a skill attribute).
  std::ofstream(root + "/reg.yaml") << "version: 1\ndefaults: {image_size: 16}\nsubsets:\n  lift_ph:" << lift
                                    << "    instruction_text: lift the cube\n    state: [obs/robot0_eef_pos]\n"
                                    << "  lift_ph_plain:" << lift;
  const IngestOptions o{.registry = root + "/reg.yaml", .input = root + "/in", .output = root + "/out", .workers = 2};
  auto rep = run_ingest(o);
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  EXPECT_EQ((*rep)["subsets"]["lift_ph"]["episodes_out"], 3);
  auto set = shards::ShardSet::open(o.output);
  ASSERT_TRUE(set.ok());
  const auto& sub = (*set)->manifest().subsets.at("lift_ph");
  EXPECT_EQ(sub.sections["normalization"]["mode"], "downstream");
  EXPECT_EQ(sub.sections["robomimic"]["masks"]["train"], nlohmann::json({"demo_0", "demo_10"}));
  EXPECT_EQ(sub.sections["robomimic"]["env_args"]["env_name"], "Lift");
  shards::Episode e;
  ASSERT_TRUE((*set)->read_episode("lift_ph", 2, &e).ok());
  EXPECT_EQ(e.source_episode_index, 2);
  EXPECT_EQ(e.source_file, "lift/ph/image.hdf5");
  ASSERT_EQ(e.num_steps, 5);
  for (int t = 0; t < 5; ++t) {
    for (int d = 0; d < 6; ++d) EXPECT_FLOAT_EQ(e.action[t * 7 + d], static_cast<float>(0.2 + 0.01 * t + 0.001 * d));
    EXPECT_EQ(e.action[t * 7 + 6], t >= 2 ? 1.f : -1.f);
  }
  EXPECT_EQ(e.state_dim, 3);
  EXPECT_EQ(e.language_instruction[0], "lift the cube");
  EXPECT_EQ(e.skill, "lift");  // no skill attribute: the instruction's verb
  EXPECT_EQ(e.views[0].jpeg.size(), 5u);
  ASSERT_TRUE((*set)->read_episode("lift_ph_plain", 2, &e).ok());
  EXPECT_TRUE(e.language_instruction.empty());
  EXPECT_EQ(e.skill, "");  // neither: none, and no key in the schema
  for (const auto& k : (*set)->manifest().subsets.at("lift_ph_plain").schema) EXPECT_NE(k.key, shards::keys::kSkill);
  fs::remove_all(root);
}

// The robomimic subset of the tests' registries (downstream, as configs/robomimic.yaml).
constexpr const char* kLiftRegistry = R"(version: 1
defaults: {image_size: 16}
subsets:
  lift_ph:
    dataset: lift/ph/image.hdf5
    format: robomimic
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image}
)";

// Downstream data is not changed silently either: a constant dimension is masked by the same
// rule (downstream: min = max) and listed in the report; the others keep their values.
TEST(Robomimic, DownstreamConstantDimensionIsMaskedAndReported) {
  std::string root = testing::fresh_dir("robomimic_constant");
  fs::create_directories(root + "/in/lift/ph");
  write_robomimic(root + "/in/lift/ph/image.hdf5", {0, 1, 2}, "", /*zero_dim=*/5);
  std::ofstream(root + "/reg.yaml") << kLiftRegistry;
  const IngestOptions o{.registry = root + "/reg.yaml", .input = root + "/in", .output = root + "/out", .workers = 2};
  auto rep = run_ingest(o);
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  const auto& sub = (*rep)["subsets"]["lift_ph"];
  EXPECT_EQ(sub["masked_dims"], nlohmann::json::array({{{"dim", 5},
                                                        {"name", "dyaw"},
                                                        {"value", 0.0},
                                                        {"constant", true},
                                                        {"min", 0.0},
                                                        {"max", 0.0},
                                                        {"count", 12}}}));
  EXPECT_EQ(sub["warnings"], nlohmann::json::array());
  EXPECT_NE(summarize_report(*rep).find("\n  masked: dyaw is 0 at every step (12 values)\n"), std::string::npos)
      << summarize_report(*rep);
  auto set = shards::ShardSet::open(o.output);
  ASSERT_TRUE(set.ok());
  const auto& norm = (*set)->manifest().subsets.at("lift_ph").sections["normalization"];
  EXPECT_EQ(norm["mode"], "downstream");
  EXPECT_EQ(norm["dims"][5]["real"], false);
  EXPECT_EQ(norm["dims"][4]["real"], true);
  fs::remove_all(root);
}

// An HDF5 dataset that cannot be read is lost source data: the other demos are written, the
// report counts the loss and the warning names the demo's dataset.
TEST(Robomimic, DemoThatCannotBeReadIsLostSourceData) {
  std::string root = testing::fresh_dir("robomimic_lost");
  fs::create_directories(root + "/in/lift/ph");
  const std::string path = root + "/in/lift/ph/image.hdf5";
  write_robomimic(path, {0, 1, 2});
  {
    hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    H5Ldelete(f, "data/demo_1/actions", H5P_DEFAULT);
    H5Fclose(f);
  }
  std::ofstream(root + "/reg.yaml") << kLiftRegistry;
  const IngestOptions o{.registry = root + "/reg.yaml", .input = root + "/in", .output = root + "/out", .workers = 2};
  auto rep = run_ingest(o);
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  const auto& sub = (*rep)["subsets"]["lift_ph"];
  EXPECT_EQ(sub["drops"], nlohmann::json({{"read_error", 1}}));
  EXPECT_EQ(sub["episodes_out"], 2);
  EXPECT_EQ(sub["lost_episodes"], 1);
  EXPECT_EQ((*rep)["totals"]["lost_episodes"], 1);
  EXPECT_EQ(data_loss_warning(*rep),
            "1 source episode lost (first: lift_ph, lift/ph/image.hdf5 offset 0 key 'data/demo_1/actions': missing "
            "dataset (present in demo_0) [read_error]); the shard set omits it");
  EXPECT_EQ(refuse_data_loss(*rep).to_string(), o.output + ": " + data_loss_warning(*rep));
  fs::remove_all(root);
}

// Found by robomimic_fuzz: a few bytes can declare any extent, and the reader allocated what a
// dataset declared before reading it (a mask of 2^40 names, a demo of 2^40 steps), and looped
// over every link a corrupt data group counted. Refused now, naming the dataset; the same
// checks hold over a file image in memory (open_image, the fuzz target's way in).
TEST(Robomimic, ExtentsTheFileCannotHoldAreRefusedBeforeReading) {
  std::string root = testing::fresh_dir("robomimic_extent");
  std::string path = root + "/lift.hdf5";
  write_robomimic(path, {0, 1});
  {  // demo_1's actions (the first dataset read): 2^40 steps declared, never written (a fill value, no storage)
    hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    hid_t g = H5Gopen2(f, "data/demo_1", H5P_DEFAULT);
    H5Ldelete(g, "actions", H5P_DEFAULT);
    hsize_t dims[2] = {hsize_t{1} << 40, 7};
    hid_t space = H5Screate_simple(2, dims, nullptr);
    hid_t ds = H5Dcreate2(g, "actions", H5T_NATIVE_DOUBLE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Dclose(ds);
    H5Sclose(space);
    H5Gclose(g);
    H5Fclose(f);
  }
  std::ifstream in(path, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  for (bool image : {false, true}) {
    auto f = image ? RobomimicFile::open_image(bytes, "mem.hdf5") : RobomimicFile::open(path);
    ASSERT_TRUE(f.ok()) << f.status().to_string();
    RawEpisode ep;
    EXPECT_TRUE((*f)->read_demo(0, &ep).ok());
    rold::Status st = (*f)->read_demo(1, &ep);
    EXPECT_EQ(st.code(), StatusCode::kDataError);
    EXPECT_EQ(st.file(), image ? "mem.hdf5" : path);
    EXPECT_EQ(st.key(), "data/demo_1/actions");
    EXPECT_EQ(st.message(), "dataset declares 61572651155456 bytes but the file stores 0 bytes of it");
  }
  auto junk = RobomimicFile::open_image("not an HDF5 file", "mem.hdf5");
  ASSERT_FALSE(junk.ok());
  EXPECT_EQ(junk.status().to_string(), "mem.hdf5: not a readable HDF5 file");
  fs::remove_all(root);
}

}  // namespace
}  // namespace rold::ingest
