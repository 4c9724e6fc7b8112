// robomimic_seeds(): robomimic HDF5 file images made with the HDF5 C API in memory (the core
// driver, no file on disk) and tests/ingest/robomimic_fixture.h, in the layout
// tests/ingest/robomimic_test.cc writes: data/demo_N
// with actions, rewards, dones, obs/* (a small image, a float state), num_samples, skill;
// data's env_args; mask/<key> as fixed and variable-length strings.
#include <hdf5.h>

#include <cstdint>
#include <string>
#include <vector>

#include "ingest/robomimic_fixture.h"
#include "seed_corpus.h"

namespace rold::fuzz {
namespace {

using testing::h5_write_dataset;
using testing::h5_write_int_attr;
using testing::h5_write_mask;
using testing::h5_write_string_attr;

struct Layout {
  std::vector<int> demos;
  bool image = true, variable_strings = false, skill = false, masks = true, float_actions = false;
};

// demo_N has 2 + N steps; actions[t][d] = 0.1 N + 0.01 t + 0.001 d, a 3 x 4 RGB image per
// step, robot0_eef_pos = (N, t, 0).
std::string file_image(const Layout& l) {
  hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_fapl_core(fapl, 1 << 16, 0);
  hid_t f = H5Fcreate("seed.hdf5", H5F_ACC_TRUNC, H5P_DEFAULT, fapl);
  // No object times: the same bytes on every run, so the replay's mutations are the same too.
  hid_t gcpl = H5Pcreate(H5P_GROUP_CREATE), dcpl = H5Pcreate(H5P_DATASET_CREATE);
  H5Pset_obj_track_times(gcpl, false);
  H5Pset_obj_track_times(dcpl, false);
  hid_t data = H5Gcreate2(f, "data", H5P_DEFAULT, gcpl, H5P_DEFAULT);
  h5_write_string_attr(data, "env_args", R"({"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}})",
                 l.variable_strings);
  for (int n : l.demos) {
    const std::string name = "demo_" + std::to_string(n);
    hid_t g = H5Gcreate2(data, name.c_str(), H5P_DEFAULT, gcpl, H5P_DEFAULT);
    hid_t obs = H5Gcreate2(g, "obs", H5P_DEFAULT, gcpl, H5P_DEFAULT);
    const hsize_t T = 2 + static_cast<hsize_t>(n);
    std::vector<double> actions, rewards, dones;
    std::vector<float> factions, pos;
    std::vector<uint8_t> img;
    for (hsize_t t = 0; t < T; ++t) {
      for (int d = 0; d < 6; ++d) actions.push_back(0.1 * n + 0.01 * static_cast<double>(t) + 0.001 * d);
      actions.push_back(t >= 1 ? 1.0 : -1.0);
      rewards.push_back(t + 1 == T);
      dones.push_back(t + 1 == T);
      pos.insert(pos.end(), {static_cast<float>(n), static_cast<float>(t), 0.f});
      for (int p = 0; p < 3 * 4; ++p) img.insert(img.end(), {static_cast<uint8_t>(10 * t), 0, 200});
    }
    for (double a : actions) factions.push_back(static_cast<float>(a));
    if (l.float_actions)
      h5_write_dataset(g, "actions", H5T_NATIVE_FLOAT, {T, 7}, factions.data(), dcpl);
    else
      h5_write_dataset(g, "actions", H5T_NATIVE_DOUBLE, {T, 7}, actions.data(), dcpl);
    h5_write_dataset(g, "rewards", H5T_NATIVE_DOUBLE, {T}, rewards.data(), dcpl);
    h5_write_dataset(g, "dones", H5T_NATIVE_DOUBLE, {T}, dones.data(), dcpl);
    h5_write_dataset(obs, "robot0_eef_pos", H5T_NATIVE_FLOAT, {T, 3}, pos.data(), dcpl);
    if (l.image) h5_write_dataset(obs, "agentview_image", H5T_NATIVE_UINT8, {T, 3, 4, 3}, img.data(), dcpl);
    h5_write_int_attr(g, "num_samples", static_cast<long long>(T));
    if (l.skill) h5_write_string_attr(g, "skill", "lift_" + std::to_string(n), l.variable_strings);
    H5Gclose(obs);
    H5Gclose(g);
  }
  H5Gclose(data);
  if (l.masks) {
    hid_t mask = H5Gcreate2(f, "mask", H5P_DEFAULT, gcpl, H5P_DEFAULT);
    h5_write_mask(mask, "train", {"demo_0", "demo_10"}, l.variable_strings, dcpl);
    h5_write_mask(mask, "valid", {"demo_1"}, l.variable_strings, dcpl);
    H5Gclose(mask);
  }
  H5Fflush(f, H5F_SCOPE_GLOBAL);
  const ssize_t n = H5Fget_file_image(f, nullptr, 0);
  std::string bytes(n > 0 ? static_cast<size_t>(n) : 0, '\0');
  if (n > 0) H5Fget_file_image(f, bytes.data(), bytes.size());
  H5Fclose(f);
  H5Pclose(dcpl);
  H5Pclose(gcpl);
  H5Pclose(fapl);
  return bytes;
}

}  // namespace

std::vector<std::string> robomimic_seeds() {
  std::vector<std::string> out;
  out.push_back(file_image({{0, 1, 10}}));
  out.push_back(file_image({{0}, false, true, true, false, true}));
  out.push_back(file_image({{2, 0}, true, false, true, true, false}));
  out.push_back(file_image({{0, 1}, true, true, false, true, false}));
  return out;
}

}  // namespace rold::fuzz
