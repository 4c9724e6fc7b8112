#include "rold/ingest/robomimic.h"

#include <hdf5.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <thread>

namespace rold::ingest {
namespace {

// RAII for HDF5 identifiers.
struct Hid {
  hid_t id = -1;
  herr_t (*close)(hid_t) = nullptr;
  Hid() = default;
  Hid(hid_t i, herr_t (*c)(hid_t)) : id(i), close(c) {}
  Hid(const Hid&) = delete;
  Hid& operator=(const Hid&) = delete;
  Hid(Hid&& o) noexcept : id(o.id), close(o.close) { o.id = -1; }
  ~Hid() {
    if (id >= 0 && close) close(id);
  }
  bool ok() const { return id >= 0; }
};

struct Silence {  // HDF5 prints its error stack by default; we report our own errors
  H5E_auto2_t func = nullptr;
  void* data = nullptr;
  Silence() {
    H5Eget_auto2(H5E_DEFAULT, &func, &data);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  ~Silence() { H5Eset_auto2(H5E_DEFAULT, func, data); }
};

Status h5_error(const std::string& file, const std::string& what, const std::string& key = "") {
  Status s = data_error(what).at_file(file);
  if (!key.empty()) s.at_key(key);
  return s;
}

// zlib's largest compression ratio (about 1032:1); szip's is below it.
constexpr uint64_t kMaxCompressionRatio = 1032;

// Before a dataset of `elements` values of `element_bytes` each is read into memory: a corrupt
// (or hostile) file can declare any extent in a few bytes, so the extent must be one the
// file's storage can hold (compressed at most kMaxCompressionRatio:1; a dataset never written
// reads as its fill value, allowed up to 64 KiB). Otherwise a 20 KB file asks for terabytes.
Status check_extent(hid_t file, hid_t ds, const std::vector<hsize_t>& dims, uint64_t element_bytes) {
  uint64_t need = element_bytes;
  for (hsize_t d : dims) {
    if (d != 0 && need > ~uint64_t{0} / d) return data_error("dataset extent overflows");
    need *= d;
  }
  hsize_t file_size = 0;
  if (H5Fget_filesize(file, &file_size) < 0) return data_error("cannot read the file size");
  const uint64_t stored = std::min<uint64_t>(H5Dget_storage_size(ds), file_size);
  if (need > (uint64_t{1} << 16) && need / kMaxCompressionRatio > stored)
    return data_error("dataset declares " + std::to_string(need) + " bytes but the file stores " +
                      std::to_string(stored) + " bytes of it");
  return {};
}

// H5Aread writes the attribute's whole extent into the buffer it is given, so an attribute
// read into one value must hold one element (a scalar or a one-element array): a corrupt
// file's larger extent would write past the buffer.
Status check_one_element(hid_t attr, const char* name) {
  Hid space(H5Aget_space(attr), H5Sclose);
  const hssize_t n = space.ok() ? H5Sget_simple_extent_npoints(space.id) : -1;
  if (n != 1)
    return data_error(std::string("attribute ") + name + " holds " +
                      (n < 0 ? "an unreadable number of" : std::to_string(n)) + " elements, expected one");
  return {};
}

// A number type that libhdf5 converts safely: an integer of 1 to 8 bytes or a float of 2 to
// 16, whose value bits (precision from offset; a float's sign, exponent and mantissa) lie
// inside its bytes. A corrupt type's offset makes libhdf5's conversion read before its own
// buffer (valgrind: H5T__bit_find under H5T__conv_i_i), so the value read would depend on
// whatever lies there.
bool sane_number_type(hid_t type) {
  const H5T_class_t cls = H5Tget_class(type);
  const size_t size = H5Tget_size(type), precision = H5Tget_precision(type), bits = 8 * size;
  const int offset = H5Tget_offset(type);
  if (precision < 1 || offset < 0 || static_cast<size_t>(offset) + precision > bits) return false;
  if (cls == H5T_INTEGER) return size >= 1 && size <= 8;
  if (cls != H5T_FLOAT || size < 2 || size > 16) return false;
  size_t spos = 0, epos = 0, esize = 0, mpos = 0, msize = 0;
  return H5Tget_fields(type, &spos, &epos, &esize, &mpos, &msize) >= 0 && spos < bits && esize >= 1 &&
         msize >= 1 && epos + esize <= bits && mpos + msize <= bits;
}

constexpr const char* kBadNumberType = "not a number type whose value bits lie inside its bytes";

Result<std::string> read_string_attr(hid_t obj, const char* name) {
  if (H5Aexists(obj, name) <= 0) return std::string();
  Hid attr(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose);
  if (!attr.ok()) return data_error(std::string("cannot open attribute ") + name);
  Hid type(H5Aget_type(attr.id), H5Tclose);
  if (H5Tget_class(type.id) != H5T_STRING) return data_error(std::string("attribute ") + name + " is not a string");
  ROLD_RETURN_IF_ERROR(check_one_element(attr.id, name));
  if (H5Tis_variable_str(type.id) > 0) {
    Hid mem(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mem.id, H5T_VARIABLE);
    char* p = nullptr;
    if (H5Aread(attr.id, mem.id, &p) < 0) return data_error(std::string("cannot read attribute ") + name);
    std::string s = p ? p : "";
    H5free_memory(p);
    return s;
  }
  size_t n = H5Tget_size(type.id);
  std::string s(n, '\0');
  if (H5Aread(attr.id, type.id, s.data()) < 0) return data_error(std::string("cannot read attribute ") + name);
  s.resize(std::strlen(s.c_str()));
  return s;
}

Result<std::vector<std::string>> read_string_dataset(hid_t file, hid_t ds) {
  Hid type(H5Dget_type(ds), H5Tclose);
  Hid space(H5Dget_space(ds), H5Sclose);
  hssize_t n = H5Sget_simple_extent_npoints(space.id);
  std::vector<std::string> out;
  if (H5Tget_class(type.id) != H5T_STRING) return data_error("mask is not a string dataset");
  if (n < 0) return data_error("cannot read the mask's extent");
  ROLD_RETURN_IF_ERROR(check_extent(file, ds, {static_cast<hsize_t>(n)}, H5Tget_size(type.id)));
  if (H5Tis_variable_str(type.id) > 0) {
    Hid mem(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mem.id, H5T_VARIABLE);
    std::vector<char*> ptrs(static_cast<size_t>(n));
    if (H5Dread(ds, mem.id, H5S_ALL, H5S_ALL, H5P_DEFAULT, ptrs.data()) < 0) return data_error("cannot read mask");
    for (char* p : ptrs) out.emplace_back(p ? p : "");
    H5Dvlen_reclaim(mem.id, space.id, H5P_DEFAULT, ptrs.data());
    return out;
  }
  size_t len = H5Tget_size(type.id);
  std::string buf(len * static_cast<size_t>(n), '\0');
  if (H5Dread(ds, type.id, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) < 0) return data_error("cannot read mask");
  for (hssize_t i = 0; i < n; ++i) {
    std::string s = buf.substr(static_cast<size_t>(i) * len, len);
    s.resize(std::strlen(s.c_str()));
    out.push_back(s);
  }
  return out;
}

struct DsInfo {
  std::string rel;  // "actions", "obs/agentview_image"
  std::vector<hsize_t> dims;
  H5T_class_t cls;
  size_t size;
  bool is_signed;
  bool sane;  // a number type libhdf5 converts safely (sane_number_type)
};

herr_t collect(hid_t, const char* name, const H5O_info_t* info, void* data) {
  if (info->type == H5O_TYPE_DATASET) static_cast<std::vector<std::string>*>(data)->push_back(name);
  return 0;
}

std::vector<std::string> list_datasets(hid_t group) {
  std::vector<std::string> names;
  H5Ovisit2(group, H5_INDEX_NAME, H5_ITER_INC, collect, &names, H5O_INFO_BASIC);
  std::sort(names.begin(), names.end());
  return names;
}

Result<DsInfo> describe(hid_t group, const std::string& rel) {
  Hid ds(H5Dopen2(group, rel.c_str(), H5P_DEFAULT), H5Dclose);
  if (!ds.ok()) return data_error("cannot open dataset");
  Hid type(H5Dget_type(ds.id), H5Tclose);
  Hid space(H5Dget_space(ds.id), H5Sclose);
  DsInfo d;
  d.rel = rel;
  int rank = H5Sget_simple_extent_ndims(space.id);
  if (rank < 0) return data_error("cannot read the dataset shape");
  d.dims.resize(static_cast<size_t>(rank));
  H5Sget_simple_extent_dims(space.id, d.dims.data(), nullptr);
  d.cls = H5Tget_class(type.id);
  d.size = H5Tget_size(type.id);
  d.is_signed = d.cls == H5T_INTEGER && H5Tget_sign(type.id) == H5T_SGN_2;
  d.sane = sane_number_type(type.id);
  return d;
}

bool is_image(const DsInfo& d) {
  return d.cls == H5T_INTEGER && d.size == 1 && !d.is_signed && d.dims.size() == 4 &&
         (d.dims[3] == 1 || d.dims[3] == 3 || d.dims[3] == 4);
}

bool wanted(const std::string& rel) {
  // Per-step data of a demo; next_obs duplicates obs shifted by one and is not read.
  return rel == "actions" || rel == "rewards" || rel == "dones" || rel == "states" || rel.rfind("obs/", 0) == 0 ||
         rel == "actions_abs" || rel.rfind("action_dict/", 0) == 0;
}

}  // namespace

RobomimicFile::~RobomimicFile() {
  if (file_ >= 0) H5Fclose(static_cast<hid_t>(file_));
}

Result<std::unique_ptr<RobomimicFile>> RobomimicFile::open(const std::string& path) {
  Silence quiet;
  if (H5Fis_hdf5(path.c_str()) <= 0) return h5_error(path, "not a readable HDF5 file");
  hid_t id = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (id < 0) return h5_error(path, "cannot open HDF5 file");
  return from_id(id, path);
}

Result<std::unique_ptr<RobomimicFile>> RobomimicFile::open_image(const std::string& bytes, const std::string& name) {
  Silence quiet;
  static constexpr char kSignature[] = "\x89HDF\r\n\x1a\n";  // the superblock's, at offset 0 (no user block)
  if (bytes.compare(0, 8, kSignature, 8) != 0) return h5_error(name, "not a readable HDF5 file");
  Hid fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  if (!fapl.ok() || H5Pset_fapl_core(fapl.id, 1 << 16, 0) < 0 ||
      H5Pset_file_image(fapl.id, const_cast<char*>(bytes.data()), bytes.size()) < 0)
    return h5_error(name, "cannot set up an in-memory HDF5 file");
  hid_t id = H5Fopen(name.c_str(), H5F_ACC_RDONLY, fapl.id);
  if (id < 0) return h5_error(name, "cannot open HDF5 file");
  return from_id(id, name);
}

Result<std::unique_ptr<RobomimicFile>> RobomimicFile::from_id(long long file_id, const std::string& path) {
  Silence quiet;
  std::unique_ptr<RobomimicFile> f(new RobomimicFile());
  f->path_ = path;
  f->file_ = file_id;
  const hid_t id = static_cast<hid_t>(file_id);
  if (H5Lexists(id, "data", H5P_DEFAULT) <= 0) return h5_error(path, "no /data group (not a robomimic file)", "data");
  Hid data(H5Gopen2(id, "data", H5P_DEFAULT), H5Gclose);
  auto env = read_string_attr(data.id, "env_args");
  if (!env.ok()) return h5_error(path, env.status().message(), "data/env_args");
  if (!env->empty()) {
    f->env_args_ = nlohmann::json::parse(*env, nullptr, false);
    if (f->env_args_.is_discarded()) return h5_error(path, "env_args is not JSON", "data/env_args");
  }
  // Demos, numerically ordered.
  H5G_info_t ginfo;
  if (!data.ok() || H5Gget_info(data.id, &ginfo) < 0) return h5_error(path, "data is not a readable group", "data");
  for (hsize_t i = 0; i < ginfo.nlinks; ++i) {
    char name[256];
    // A link that cannot be read ends the listing: a corrupt group may count 2^64 links.
    if (H5Lget_name_by_idx(data.id, ".", H5_INDEX_NAME, H5_ITER_INC, i, name, sizeof name, H5P_DEFAULT) < 0)
      return h5_error(path, "cannot read link " + std::to_string(i) + " of data", "data");
    std::string n = name;
    if (n.rfind("demo_", 0) == 0 && n.size() > 5 &&
        std::all_of(n.begin() + 5, n.end(), [](char c) { return c >= '0' && c <= '9'; }))
      f->demos_.push_back(n);
  }
  std::sort(f->demos_.begin(), f->demos_.end(), [](const std::string& a, const std::string& b) {
    return std::atoll(a.c_str() + 5) < std::atoll(b.c_str() + 5);
  });
  if (f->demos_.empty()) return h5_error(path, "no data/demo_N groups", "data");
  // Filter keys.
  if (H5Lexists(id, "mask", H5P_DEFAULT) > 0) {
    Hid mask(H5Gopen2(id, "mask", H5P_DEFAULT), H5Gclose);
    for (const auto& name : list_datasets(mask.id)) {
      Hid ds(H5Dopen2(mask.id, name.c_str(), H5P_DEFAULT), H5Dclose);
      auto v = read_string_dataset(id, ds.id);
      if (!v.ok()) return h5_error(path, v.status().message(), "mask/" + name);
      f->masks_[name] = std::move(v).value();
    }
  }
  // The spec, from the first demo.
  std::string first = "data/" + f->demos_[0];
  Hid demo(H5Gopen2(id, first.c_str(), H5P_DEFAULT), H5Gclose);
  f->spec_.steps_name = "steps";
  for (const auto& rel : list_datasets(demo.id)) {
    if (!wanted(rel)) continue;
    auto d = describe(demo.id, rel);
    if (!d.ok()) return h5_error(path, d.status().message(), first + "/" + rel);
    if (d->dims.empty()) return h5_error(path, "per-step dataset is a scalar", first + "/" + rel);
    if (d->cls != H5T_FLOAT && d->cls != H5T_INTEGER) continue;  // e.g. strings: not per-step numbers
    if (!d->sane) return h5_error(path, kBadNumberType, first + "/" + rel);
    FeatureLeaf leaf;
    leaf.path = "steps/" + rel;
    leaf.per_step = true;
    int64_t per = 1;
    for (size_t k = 1; k < d->dims.size(); ++k) {
      if (d->dims[k] > static_cast<hsize_t>(kMaxElementsPerStep) ||
          (per *= static_cast<int64_t>(d->dims[k])) > kMaxElementsPerStep)
        return h5_error(path, "more than " + std::to_string(kMaxElementsPerStep) + " values per step",
                        first + "/" + rel);
      leaf.shape.push_back(static_cast<int64_t>(d->dims[k]));
    }
    if (is_image(*d)) {
      leaf.kind = FeatureLeaf::Kind::kImage;
      leaf.dtype = "uint8";
      leaf.image_format = "raw";
    } else {
      leaf.kind = FeatureLeaf::Kind::kTensor;
      leaf.dtype = d->cls == H5T_FLOAT ? (d->size == 8 ? "float64" : "float32") : "int64";
    }
    f->spec_.leaves.push_back(std::move(leaf));
  }
  if (!f->spec_.find("steps/actions")) return h5_error(path, "the first demo has no actions", first + "/actions");
  return f;
}

Result<std::string> RobomimicFile::demo_attribute(size_t i, const std::string& name) {
  Silence quiet;
  if (i >= demos_.size()) return invalid_argument("demo index out of range");
  const std::string gname = "data/" + demos_[i];
  Hid demo(H5Gopen2(static_cast<hid_t>(file_), gname.c_str(), H5P_DEFAULT), H5Gclose);
  if (!demo.ok()) return h5_error(path_, "cannot open demo", gname);
  auto v = read_string_attr(demo.id, name.c_str());
  if (!v.ok()) return h5_error(path_, v.status().message(), gname + "/" + name);
  return v;
}

Status RobomimicFile::read_demo(size_t i, RawEpisode* out) {
  Silence quiet;
  if (i >= demos_.size()) return invalid_argument("demo index out of range");
  std::string gname = "data/" + demos_[i];
  hid_t fid = static_cast<hid_t>(file_);
  Hid demo(H5Gopen2(fid, gname.c_str(), H5P_DEFAULT), H5Gclose);
  if (!demo.ok()) return h5_error(path_, "cannot open demo", gname);
  out->source_file = path_;
  out->source_offset = 0;
  out->source_index = std::atoll(demos_[i].c_str() + 5);
  out->leaves.clear();
  out->num_steps = -1;
  // rold's simulator labels each demo with its task family; real robomimic files have none.
  auto skill = read_string_attr(demo.id, "skill");
  if (!skill.ok()) return h5_error(path_, skill.status().message(), gname + "/skill");
  out->skill = std::move(skill).value();
  for (const FeatureLeaf& leaf : spec_.leaves) {
    std::string rel = leaf.path.substr(6);
    std::string key = gname + "/" + rel;
    if (H5Lexists(demo.id, rel.substr(0, rel.find('/')).c_str(), H5P_DEFAULT) <= 0 ||
        H5Lexists(demo.id, rel.c_str(), H5P_DEFAULT) <= 0)
      return h5_error(path_, "missing dataset (present in " + demos_[0] + ")", key);
    auto d = describe(demo.id, rel);
    if (!d.ok()) return h5_error(path_, d.status().message(), key);
    if (!d->sane) return h5_error(path_, kBadNumberType, key);
    std::vector<int64_t> shape;
    for (size_t k = 1; k < d->dims.size(); ++k) shape.push_back(static_cast<int64_t>(d->dims[k]));
    if (d->dims.empty() || shape != leaf.shape)
      return h5_error(path_, "per-step shape differs from " + demos_[0] + "'s", key);
    int64_t T = static_cast<int64_t>(d->dims[0]);
    if (out->num_steps < 0) out->num_steps = T;
    else if (T != out->num_steps)
      return h5_error(path_, "has " + std::to_string(T) + " steps, other datasets of the demo have " +
                                 std::to_string(out->num_steps), key);
    Hid ds(H5Dopen2(demo.id, rel.c_str(), H5P_DEFAULT), H5Dclose);
    if (Status st = check_extent(fid, ds.id, d->dims, d->size); !st.ok()) return h5_error(path_, st.message(), key);
    LeafValue v;
    v.spec = &leaf;
    v.steps = T;
    int64_t per = leaf.elements_per_step();
    if (leaf.kind == FeatureLeaf::Kind::kImage) {
      std::string buf(static_cast<size_t>(T * per), '\0');
      if (T > 0 && H5Dread(ds.id, H5T_NATIVE_UINT8, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) < 0)
        return h5_error(path_, "cannot read dataset", key);
      v.bytes.reserve(static_cast<size_t>(T));
      for (int64_t t = 0; t < T; ++t) v.bytes.push_back(buf.substr(static_cast<size_t>(t * per), static_cast<size_t>(per)));
    } else {
      v.numbers.resize(static_cast<size_t>(T * per));
      if (T * per > 0 && H5Dread(ds.id, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.numbers.data()) < 0)
        return h5_error(path_, "cannot read dataset as numbers", key);
    }
    out->leaves.emplace(leaf.path, std::move(v));
  }
  // num_samples, when present, must agree.
  if (H5Aexists(demo.id, "num_samples") > 0) {
    Hid attr(H5Aopen(demo.id, "num_samples", H5P_DEFAULT), H5Aclose);
    Hid type(attr.ok() ? H5Aget_type(attr.id) : hid_t{-1}, H5Tclose);
    if (!type.ok() || H5Tget_class(type.id) != H5T_INTEGER || !sane_number_type(type.id))
      return h5_error(path_, "num_samples is not an integer of 1 to 8 bytes", gname + "/num_samples");
    if (Status st = check_one_element(attr.id, "num_samples"); !st.ok())
      return h5_error(path_, st.message(), gname + "/num_samples");
    long long n = -1;
    if (H5Aread(attr.id, H5T_NATIVE_LLONG, &n) >= 0 && n != out->num_steps)
      return h5_error(path_, "num_samples " + std::to_string(n) + " != " + std::to_string(out->num_steps) + " steps",
                      gname + "/num_samples");
  }
  if (out->num_steps < 0) out->num_steps = 0;
  return {};
}

double robomimic_check_seconds(uint64_t file_bytes) {
  return 120.0 + static_cast<double>(file_bytes) / static_cast<double>(8 << 20);
}

Status check_robomimic_file_in_child(const std::string& path, double seconds) {
  if (!(seconds > 0)) return {};
  const pid_t pid = ::fork();
  if (pid < 0) return io_error("cannot fork to check the HDF5 file: " + std::string(std::strerror(errno))).at_file(path);
  if (pid == 0) {  // the child: read everything, then leave without running any destructor
    auto f = RobomimicFile::open(path);
    if (f.ok()) {
      RawEpisode ep;
      for (size_t i = 0; i < (*f)->demos().size(); ++i) {
        (void)(*f)->demo_attribute(i, "seed");
        (void)(*f)->read_demo(i, &ep);
      }
    }
    ::_exit(0);
  }
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  int status = 0;
  for (auto pause = std::chrono::milliseconds(1);; pause = std::min(pause * 2, std::chrono::milliseconds(50))) {
    const pid_t r = ::waitpid(pid, &status, WNOHANG);
    if (r == pid) break;
    if (r < 0 && errno != EINTR) return io_error("waiting for the HDF5 check: " + std::string(std::strerror(errno))).at_file(path);
    if (std::chrono::steady_clock::now() > deadline) {
      ::kill(pid, SIGKILL);
      while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
      }
      char what[160];
      std::snprintf(what, sizeof what,
                    "libhdf5 did not finish reading the file within %g s (it hangs on some corrupt files): "
                    "not ingested",
                    seconds);
      return data_error(what).at_file(path);
    }
    std::this_thread::sleep_for(pause);
  }
  if (WIFSIGNALED(status)) {
    const int sig = WTERMSIG(status);
    return data_error("libhdf5 crashed reading the file (signal " + std::to_string(sig) + ", " + ::strsignal(sig) +
                      "): the file is corrupt; not ingested")
        .at_file(path);
  }
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
    return data_error("the HDF5 check of the file ended with status " + std::to_string(WEXITSTATUS(status)) +
                      ": not ingested")
        .at_file(path);
  return {};
}

}  // namespace rold::ingest
