// libFuzzer target: ingest::RobomimicFile over an HDF5 file image (formats.md 6.1): the
// layout checks of open (data/demo_N, env_args, masks, demo 0's spec) and the reads of the
// first demos (read_demo, demo_attribute). Beyond "no crash": an error is a DataError naming
// the file; an opened file has demos named demo_<digits> in numeric order and a per-step
// actions leaf; a demo read has every leaf of the spec with the same step count, steps x
// per-step numbers (or steps images of H x W x C bytes), and reading it again gives the same.
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>

#include <hdf5.h>

#include "fuzz_check.h"
#include "rold/ingest/robomimic.h"

// libhdf5 (Debian's 1.10, not instrumented) is not ours to fix: on a corrupt file it may ask
// malloc for an impossible size, which glibc refuses with NULL and HDF5 reports as an error,
// so ASan is told to do the same; and its error paths leak a little, which LSan is told to
// ignore inside libhdf5 only. Our reader's own allocations and leaks are still checked.
extern "C" const char* __asan_default_options() { return "allocator_may_return_null=1"; }
extern "C" const char* __lsan_default_suppressions() { return "leak:libhdf5\n"; }

namespace {

constexpr size_t kDemosRead = 3;

void check_error(const rold::Status& st) {
  FUZZ_CHECK(st.code() == rold::StatusCode::kDataError);
  FUZZ_CHECK(st.file() == "fuzz/demo.hdf5");
}

void check_file(const std::string& input) {
  using namespace rold::ingest;
  auto r = RobomimicFile::open_image(input, "fuzz/demo.hdf5");
  if (!r.ok()) {
    check_error(r.status());
    return;
  }
  RobomimicFile& f = **r;
  FUZZ_CHECK(!f.demos().empty() && f.features().find("steps/actions") != nullptr);
  for (size_t i = 0; i < f.demos().size(); ++i) {
    const std::string& d = f.demos()[i];
    FUZZ_CHECK(d.size() > 5 && d.rfind("demo_", 0) == 0);
    if (i) FUZZ_CHECK(std::atoll(f.demos()[i - 1].c_str() + 5) <= std::atoll(d.c_str() + 5));
  }
  for (size_t i = 0; i < f.demos().size() && i < kDemosRead; ++i) {
    auto skill = f.demo_attribute(i, "skill");
    if (!skill.ok()) check_error(skill.status());
    RawEpisode ep;
    rold::Status st = f.read_demo(i, &ep);
    if (!st.ok()) {
      check_error(st);
      continue;
    }
    FUZZ_CHECK(ep.num_steps >= 0 && ep.leaves.size() == f.features().leaves.size());
    for (const FeatureLeaf& leaf : f.features().leaves) {
      const LeafValue* v = ep.find(leaf.path);
      FUZZ_CHECK(v != nullptr && v->steps == ep.num_steps);
      const int64_t per = leaf.elements_per_step();
      if (leaf.kind == FeatureLeaf::Kind::kImage) {
        FUZZ_CHECK(static_cast<int64_t>(v->bytes.size()) == ep.num_steps);
        for (const std::string& b : v->bytes) FUZZ_CHECK(static_cast<int64_t>(b.size()) == per);
      } else {
        FUZZ_CHECK(static_cast<int64_t>(v->numbers.size()) == ep.num_steps * per);
      }
    }
    RawEpisode again;
    FUZZ_CHECK(f.read_demo(i, &again).ok() && again.num_steps == ep.num_steps);
    for (const auto& [k, v] : ep.leaves) {
      const LeafValue* w = again.find(k);
      FUZZ_CHECK(w && w->bytes == v.bytes && w->numbers.size() == v.numbers.size());
      FUZZ_CHECK(v.numbers.empty() ||
                 std::memcmp(w->numbers.data(), v.numbers.data(), v.numbers.size() * sizeof(double)) == 0);
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  check_file(std::string(reinterpret_cast<const char*>(data), size));
  // The reader closed every HDF5 object it opened, and with them the file.
  FUZZ_CHECK(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);
  // libhdf5 keeps freed blocks on its free lists for reuse; a corrupt variable-length string
  // can make it allocate (and keep) a conversion buffer of up to gigabytes, which would then
  // count against every later input's RSS. Released here, so each input is measured alone.
  H5garbage_collect();
  return 0;
}
