// robomimic HDF5 (formats.md 6.1): data/demo_N/{actions, obs/*, rewards, dones},
// mask/<filter key> lists of demo names, data attributes env_args (JSON) and total. Each
// demo is read on its own (one dataset at a time, never the whole file) into the same
// RawEpisode form the TFDS reader produces, with leaves "steps/actions", "steps/rewards",
// "steps/dones", "steps/obs/<key>"; uint8 H x W x C observations are images ("raw"); a
// demo's string attribute `skill` (written by rold's simulator) becomes RawEpisode::skill.
// HDF5 is not thread-safe here: use one file object from one thread.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/ingest/tfds.h"
#include "rold/shards/status.h"

namespace rold::ingest {

class RobomimicFile {
 public:
  static Result<std::unique_ptr<RobomimicFile>> open(const std::string& path);
  // The same over a file image in memory (HDF5's core driver, nothing written to disk);
  // name labels errors as the path does (the fuzz target reads its inputs so).
  static Result<std::unique_ptr<RobomimicFile>> open_image(const std::string& bytes, const std::string& name);
  ~RobomimicFile();

  const std::string& path() const { return path_; }
  // The leaves of demo 0 (every demo must have the same keys and per-step shapes).
  const FeatureSpec& features() const { return spec_; }
  // Demo names in numeric order (demo_0, demo_1, demo_2, ..., demo_10).
  const std::vector<std::string>& demos() const { return demos_; }
  // env_args parsed (an empty object when absent); filter keys -> demo names.
  const nlohmann::json& env_args() const { return env_args_; }
  const std::map<std::string, std::vector<std::string>>& masks() const { return masks_; }

  // Reads demo i; errors name the file and the dataset.
  Status read_demo(size_t i, RawEpisode* out);
  // The string attribute `name` of demo i ("" when the demo has none), e.g. rold's `seed`
  // (the Env::reset seed of a simulated demo, decimal) or `skill`.
  Result<std::string> demo_attribute(size_t i, const std::string& name);

 private:
  RobomimicFile() = default;
  // Reads the layout of an opened file (id: its hid_t, owned from here on).
  static Result<std::unique_ptr<RobomimicFile>> from_id(long long id, const std::string& path);
  std::string path_;
  long long file_ = -1;  // hid_t
  FeatureSpec spec_;
  std::vector<std::string> demos_;
  nlohmann::json env_args_ = nlohmann::json::object();
  std::map<std::string, std::vector<std::string>> masks_;
};

// libhdf5 1.10 (Debian's) can crash, hang or allocate without bound on a corrupt file
// (docs/reliability.md, "libhdf5 on corrupt files"), which no check of ours can precede.
// So before a robomimic file is read in this process, a forked child opens it and reads all
// of it (every demo's attributes and datasets) once. A child killed by a signal, or still
// running after `seconds` (then killed), makes the file a DataError naming it and what
// happened; a child that finishes lets the caller go on, whatever data errors it met (the
// caller meets them again and reports them as usual). seconds <= 0: no check. Call it
// before starting threads that could hold locks the child needs (rold ingest: at planning).
Status check_robomimic_file_in_child(const std::string& path, double seconds);
// The deadline check_robomimic_file_in_child gets by default: 120 s plus 1 s per 8 MiB of
// the file (the full read takes far less: docs/ingest.md).
double robomimic_check_seconds(uint64_t file_bytes);

}  // namespace rold::ingest
