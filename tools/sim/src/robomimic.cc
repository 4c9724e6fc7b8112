#include "rold/sim/robomimic.h"

#include <hdf5.h>

#include <algorithm>
#include <filesystem>

#include <nlohmann/json.hpp>

#include "rold/sim/rollout.h"

namespace rold::sim {

namespace {

struct H5 {  // closes an HDF5 handle
  hid_t id;
  herr_t (*close)(hid_t);
  ~H5() {
    if (id >= 0) close(id);
  }
};

struct DownstreamTask {
  std::string name, env_name;
  TaskFamily family;
};

const std::vector<DownstreamTask>& table() {
  static const std::vector<DownstreamTask> kAll = {
      {"lift", "RoldLift", TaskFamily::kLift},
      {"can", "RoldPickPlaceCan", TaskFamily::kPickPlaceCan},
      {"insertion", "RoldInsertion", TaskFamily::kInsertion},
      {"button", "RoldPressButton", TaskFamily::kPressButton},
      {"drawer", "RoldOpenDrawer", TaskFamily::kOpenDrawer},
      {"square", "RoldNutAssemblySquare", TaskFamily::kNutAssemblySquare},
      {"assembly", "RoldAssembly", TaskFamily::kAssembly},
      {"hammer", "RoldHammer", TaskFamily::kHammer},
      {"bin", "RoldBinPicking", TaskFamily::kBinPicking},
  };
  return kAll;
}

Status h5_fail(const std::string& path, const std::string& what) { return io_error("HDF5: " + what).at_file(path); }

// A dataset of doubles/floats/uint8 with the given dims, no timestamps (deterministic bytes).
Status write_dataset(hid_t group, const std::string& name, hid_t mem_type, hid_t file_type,
                     const std::vector<hsize_t>& dims, const void* data, const std::string& path) {
  H5 space{H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose};
  H5 dcpl{H5Pcreate(H5P_DATASET_CREATE), H5Pclose};
  H5Pset_obj_track_times(dcpl.id, false);
  H5 ds{H5Dcreate2(group, name.c_str(), file_type, space.id, H5P_DEFAULT, dcpl.id, H5P_DEFAULT), H5Dclose};
  if (ds.id < 0) return h5_fail(path, "cannot create dataset " + name);
  if (H5Dwrite(ds.id, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
    return h5_fail(path, "cannot write dataset " + name);
  return {};
}

Status write_string_attr(hid_t obj, const char* name, const std::string& value, const std::string& path) {
  H5 type{H5Tcopy(H5T_C_S1), H5Tclose};
  H5Tset_size(type.id, std::max<size_t>(1, value.size()));
  H5Tset_strpad(type.id, H5T_STR_NULLPAD);
  H5 space{H5Screate(H5S_SCALAR), H5Sclose};
  H5 a{H5Acreate2(obj, name, type.id, space.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
  if (a.id < 0 || H5Awrite(a.id, type.id, value.data()) < 0) return h5_fail(path, std::string("attribute ") + name);
  return {};
}

Status write_int_attr(hid_t obj, const char* name, int64_t value, const std::string& path) {
  H5 space{H5Screate(H5S_SCALAR), H5Sclose};
  H5 a{H5Acreate2(obj, name, H5T_STD_I64LE, space.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
  if (a.id < 0 || H5Awrite(a.id, H5T_NATIVE_INT64, &value) < 0) return h5_fail(path, std::string("attribute ") + name);
  return {};
}

hid_t make_group(hid_t parent, const std::string& name) {
  H5 gcpl{H5Pcreate(H5P_GROUP_CREATE), H5Pclose};
  H5Pset_obj_track_times(gcpl.id, false);
  return H5Gcreate2(parent, name.c_str(), H5P_DEFAULT, gcpl.id, H5P_DEFAULT);
}

Status write_mask(hid_t mask, const std::string& name, const std::vector<std::string>& demos, const std::string& path) {
  size_t len = 1;
  for (const auto& d : demos) len = std::max(len, d.size());
  std::vector<char> buf(len * demos.size(), 0);
  for (size_t i = 0; i < demos.size(); ++i) std::copy(demos[i].begin(), demos[i].end(), buf.begin() + i * len);
  H5 type{H5Tcopy(H5T_C_S1), H5Tclose};
  H5Tset_size(type.id, len);
  H5Tset_strpad(type.id, H5T_STR_NULLPAD);
  return write_dataset(mask, name, type.id, type.id, {demos.size()}, buf.data(), path);
}

struct Demo {
  EpisodeRecord rec;
};

}  // namespace

const std::vector<std::string>& downstream_tasks() {
  static const std::vector<std::string> kNames = [] {
    std::vector<std::string> v;
    for (const auto& t : table()) v.push_back(t.name);
    return v;
  }();
  return kNames;
}

Result<EnvConfig> downstream_env_config(const std::string& task, bool images) {
  for (const auto& t : table()) {
    if (t.name != task) continue;
    EnvConfig c;
    c.embodiment = "sim_panda";
    c.task = t.family;
    c.control_hz = 10;
    c.action.kind = ActionKind::kDeltaPosEuler;
    c.action.pos_scale = 1.0 / 0.025;  // the Panda's per-step limit at 10 Hz
    c.action.rot_scale = 1.0 / 0.15;
    c.action.gripper = {GripperConvention::Kind::kBinary, true, -1.0f, 1.0f};
    c.action.clip = 1.0;
    if (images) c.cameras = {{CameraMount::kFront, 84, 84}, {CameraMount::kWrist, 84, 84}};
    return c;
  }
  std::string names;
  for (const auto& t : table()) names += (names.empty() ? "" : ", ") + t.name;
  return invalid_argument("unknown downstream task '" + task + "' (" + names + ")");
}

Result<std::vector<DownstreamFileReport>> write_downstream(const DownstreamOptions& opt) {
  std::vector<DownstreamFileReport> reports;
  std::vector<std::string> tasks = opt.tasks.empty() ? downstream_tasks() : opt.tasks;
  for (const auto& task : tasks) {
    ROLD_ASSIGN_OR_RETURN(EnvConfig cfg, downstream_env_config(task, opt.images));
    ROLD_ASSIGN_OR_RETURN(auto env, Env::create(cfg));
    std::string env_name;
    for (const auto& t : table())
      if (t.name == task) env_name = t.env_name;
    for (DemoQuality q : {DemoQuality::kProficient, DemoQuality::kMixed}) {
      const std::string qname = q == DemoQuality::kProficient ? "ph" : "mh";
      const std::string dir = opt.output + "/" + task + "/" + qname;
      std::error_code ec;
      std::filesystem::create_directories(dir, ec);
      if (ec) return io_error("cannot create " + dir + ": " + ec.message());
      const std::string path = dir + "/image.hdf5";
      DownstreamFileReport rep;
      rep.path = path;
      // Collect successful demos.
      std::vector<EpisodeRecord> demos;
      std::vector<uint64_t> seeds;  // each demo's Env::reset seed
      const int wanted = q == DemoQuality::kMixed && opt.demos_mh >= 0 ? opt.demos_mh : opt.demos;
      for (int attempt = 0; static_cast<int>(demos.size()) < wanted && attempt < wanted * 4; ++attempt) {
        const uint64_t seed = derive_seed(opt.seed, task + "/" + qname, static_cast<uint64_t>(attempt));
        Rng rng(seed);
        RolloutOptions ro;
        ro.keep_states = true;
        ro.linger_s = 0.0;
        if (q == DemoQuality::kProficient) {
          ro.noise = {0.04, 0.0, 0.01};
        } else {  // three operators: better, okay, worse (robomimic MH)
          const int op = attempt % 3;
          const double sig[3] = {0.08, 0.2, 0.35};
          const double pause[3] = {0.0, 0.03, 0.08};
          ro.noise = {sig[op], pause[op], 0.02 + 0.02 * op};
        }
        ROLD_ASSIGN_OR_RETURN(EpisodeRecord rec, run_expert_episode(*env, seed, ro));
        ++rep.attempts;
        if (!rec.success) continue;
        ++rep.expert_successes;
        demos.push_back(std::move(rec));
        seeds.push_back(seed);
      }
      // Write the file.
      H5 fapl{H5Pcreate(H5P_FILE_ACCESS), H5Pclose};
      H5Pset_libver_bounds(fapl.id, H5F_LIBVER_V18, H5F_LIBVER_V18);
      H5 fcpl{H5Pcreate(H5P_FILE_CREATE), H5Pclose};
      H5Pset_obj_track_times(fcpl.id, false);  // the root group too: no timestamps anywhere
      H5 file{H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.id, fapl.id), H5Fclose};
      if (file.id < 0) return h5_fail(path, "cannot create the file");
      H5 data{make_group(file.id, "data"), H5Gclose};
      int64_t total = 0;
      std::vector<std::string> names;
      for (size_t i = 0; i < demos.size(); ++i) {
        const EpisodeRecord& r = demos[i];
        const std::string name = "demo_" + std::to_string(i);
        names.push_back(name);
        H5 g{make_group(data.id, name), H5Gclose};
        const hsize_t n = static_cast<hsize_t>(r.steps);
        std::vector<float> actions;
        for (const auto& a : r.actions) actions.insert(actions.end(), a.begin(), a.end());  // clipped by the spec
        const hsize_t adim = r.actions.empty() ? 7 : r.actions[0].size();
        ROLD_RETURN_IF_ERROR(write_dataset(g.id, "actions", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, {n, adim}, actions.data(), path));
        std::vector<float> rewards(n), dones(n);
        for (hsize_t t = 0; t < n; ++t) {
          rewards[t] = r.success_at[t] ? 1.0f : 0.0f;
          dones[t] = t + 1 == n ? 1.0f : 0.0f;
        }
        ROLD_RETURN_IF_ERROR(write_dataset(g.id, "rewards", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, {n}, rewards.data(), path));
        ROLD_RETURN_IF_ERROR(write_dataset(g.id, "dones", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, {n}, dones.data(), path));
        std::vector<double> states;
        for (const auto& s : r.states) states.insert(states.end(), s.begin(), s.end());
        const hsize_t sdim = r.states.empty() ? 0 : r.states[0].size();
        ROLD_RETURN_IF_ERROR(write_dataset(g.id, "states", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, {n, sdim}, states.data(), path));
        H5 obs{make_group(g.id, "obs"), H5Gclose};
        auto low = [&](const std::string& key, const std::string& src, int dims) -> Status {
          std::vector<double> v;
          for (const auto& o : r.observations) {
            const auto& x = o.low_dim.at(src);
            v.insert(v.end(), x.begin(), x.end());
          }
          return write_dataset(obs.id, key, H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, {n, static_cast<hsize_t>(dims)}, v.data(), path);
        };
        ROLD_RETURN_IF_ERROR(low("robot0_eef_pos", "ee_pos", 3));
        ROLD_RETURN_IF_ERROR(low("robot0_eef_quat", "ee_quat", 4));
        ROLD_RETURN_IF_ERROR(low("robot0_gripper_qpos", "gripper_qpos", 2));
        const int odim = static_cast<int>(r.observations[0].low_dim.at("object").size());
        ROLD_RETURN_IF_ERROR(low("object", "object", odim));
        if (opt.images) {
          const char* keys[2] = {"agentview_image", "robot0_eye_in_hand_image"};
          for (int c = 0; c < 2; ++c) {
            std::vector<uint8_t> px;
            const Image& first = r.observations[0].images[c];
            for (const auto& o : r.observations) px.insert(px.end(), o.images[c].rgb.begin(), o.images[c].rgb.end());
            ROLD_RETURN_IF_ERROR(write_dataset(obs.id, keys[c], H5T_NATIVE_UINT8, H5T_STD_U8LE,
                                               {n, static_cast<hsize_t>(first.height), static_cast<hsize_t>(first.width), 3},
                                               px.data(), path));
          }
        }
        ROLD_RETURN_IF_ERROR(write_int_attr(g.id, "num_samples", static_cast<int64_t>(n), path));
        nlohmann::ordered_json meta;
        meta["lang"] = r.instruction;
        ROLD_RETURN_IF_ERROR(write_string_attr(g.id, "ep_meta", meta.dump(), path));
        // rold's own attribute (real robomimic files have none): the ingest's skill label.
        ROLD_RETURN_IF_ERROR(write_string_attr(g.id, "skill", task_family_name(cfg.task), path));
        // rold's own too: the Env::reset seed the demo started from (decimal text: a uint64
        // does not fit HDF5's int64 attribute), so that a demo can be replayed.
        ROLD_RETURN_IF_ERROR(write_string_attr(g.id, "seed", std::to_string(seeds[i]), path));
        total += static_cast<int64_t>(n);
        rep.samples += static_cast<int>(n);
      }
      ROLD_RETURN_IF_ERROR(write_int_attr(data.id, "total", total, path));
      nlohmann::ordered_json env_args;
      env_args["env_name"] = env_name;
      env_args["type"] = 2;
      env_args["env_kwargs"] = {{"simulator", "rold sim (MuJoCo 2.2)"}, {"robot", "sim_panda"},
                                {"control_freq", 10}, {"quality", qname},
                                {"action", "dpos/0.025, drot/0.15 (rpy), gripper -1 open +1 close"}};
      ROLD_RETURN_IF_ERROR(write_string_attr(data.id, "env_args", env_args.dump(), path));
      // 90/10 train/valid split over the sorted demo names (as split_train_val.py does).
      std::vector<std::string> sorted = names;
      std::sort(sorted.begin(), sorted.end());
      std::vector<std::string> train, valid;
      Rng split_rng(derive_seed(opt.seed, task + "/" + qname + "/split", 0));  // not the path: outputs must not matter
      const int n_valid = std::max(sorted.size() >= 2 ? 1 : 0, static_cast<int>(sorted.size() / 10));
      std::vector<size_t> order(sorted.size());
      for (size_t i = 0; i < order.size(); ++i) order[i] = i;
      for (size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[split_rng.uniform_int(static_cast<int>(i))]);
      std::vector<bool> is_valid(sorted.size(), false);
      for (int i = 0; i < n_valid; ++i) is_valid[order[i]] = true;
      for (size_t i = 0; i < sorted.size(); ++i) (is_valid[i] ? valid : train).push_back(sorted[i]);
      H5 mask{make_group(file.id, "mask"), H5Gclose};
      if (!train.empty()) ROLD_RETURN_IF_ERROR(write_mask(mask.id, "train", train, path));
      if (!valid.empty()) ROLD_RETURN_IF_ERROR(write_mask(mask.id, "valid", valid, path));
      rep.demos = static_cast<int>(demos.size());
      reports.push_back(rep);
    }
  }
  return reports;
}

}  // namespace rold::sim
