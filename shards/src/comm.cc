#include "rold/shards/comm.h"

#include <algorithm>
#include <climits>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <type_traits>

#if ROLD_HAVE_MPI
#define OMPI_SKIP_MPICXX 1
#define MPICH_SKIP_MPICXX 1
#include <mpi.h>
#endif

namespace rold::shards {

namespace {

bool env_set(const char* name) {
  const char* v = std::getenv(name);
  return v && *v;
}

long env_long(const char* name) {
  const char* v = std::getenv(name);
  if (!v || !*v) return 0;
  char* end = nullptr;
  long n = std::strtol(v, &end, 10);
  return *end ? 0 : n;
}

#if ROLD_HAVE_MPI
Status mpi_status(int err, const char* what) {
  if (err == MPI_SUCCESS) return Status();
  char text[MPI_MAX_ERROR_STRING];
  int len = 0;
  if (MPI_Error_string(err, text, &len) != MPI_SUCCESS) len = std::snprintf(text, sizeof text, "error %d", err);
  return internal_error(std::string(what) + ": " + std::string(text, size_t(len)));
}

void finalize_at_exit() {
  int finalized = 0;
  MPI_Finalized(&finalized);
  if (!finalized) MPI_Finalize();
}

template <typename T>
Status allreduce_chunks(T* data, size_t n, MPI_Datatype type) {
  constexpr size_t kMax = size_t(INT_MAX);
  for (size_t i = 0; i < n; i += kMax) {
    const int count = int(std::min(kMax, n - i));
    ROLD_RETURN_IF_ERROR(
        mpi_status(MPI_Allreduce(MPI_IN_PLACE, data + i, count, type, MPI_SUM, MPI_COMM_WORLD), "MPI_Allreduce"));
  }
  return Status();
}
#endif

}  // namespace

bool mpi_built_in() { return ROLD_HAVE_MPI != 0; }

bool launched_by_mpi() {
  if (env_set("OMPI_COMM_WORLD_SIZE") || env_set("PMI_SIZE") || env_set("PMIX_RANK")) return true;
  return env_set("SLURM_PROCID") && env_long("SLURM_NTASKS") > 1 && (env_set("PMI_FD") || env_set("PMIX_NAMESPACE"));
}

Comm& Comm::world() {
  static Comm comm;
  return comm;
}

Comm::Comm() {
  if (!launched_by_mpi()) return;
#if ROLD_HAVE_MPI
  int initialized = 0;
  MPI_Initialized(&initialized);
  if (!initialized) {
    int provided = 0;
    if (MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS) {
      std::fprintf(stderr, "rold: MPI_Init_thread failed\n");
      std::_Exit(70);
    }
    std::atexit(finalize_at_exit);
  }
  // Errors come back as codes (Status), not the default abort.
  MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
  MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
  MPI_Comm_size(MPI_COMM_WORLD, &size_);
  mpi_ = true;
#else
  warning_ =
      "started by an MPI launcher, but this rold was built without MPI (ROLD_MPI off or no MPI found): every "
      "process runs alone as a one-process group";
#endif
}

Status Comm::barrier() {
#if ROLD_HAVE_MPI
  if (mpi_) return mpi_status(MPI_Barrier(MPI_COMM_WORLD), "MPI_Barrier");
#endif
  return Status();
}

Status Comm::allreduce_sum(float* data, size_t n) { return sum_over_ranks(data, n); }
Status Comm::allreduce_sum(double* data, size_t n) { return sum_over_ranks(data, n); }

template <typename T>
Status Comm::sum_over_ranks(T* data, size_t n) {
#if ROLD_HAVE_MPI
  if (mpi_ && size_ > 1) return allreduce_chunks(data, n, std::is_same_v<T, float> ? MPI_FLOAT : MPI_DOUBLE);
#endif
  (void)data;
  (void)n;
  return Status();
}

Result<int> Comm::allreduce_max(int value) {
#if ROLD_HAVE_MPI
  if (mpi_ && size_ > 1) {
    int out = value;
    ROLD_RETURN_IF_ERROR(
        mpi_status(MPI_Allreduce(&value, &out, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD), "MPI_Allreduce(max)"));
    return out;
  }
#endif
  return value;
}

Status Comm::broadcast(std::string& text, int root) {
  if (root < 0 || root >= size_)
    return invalid_argument("broadcast root " + std::to_string(root) + " is not a rank of " + std::to_string(size_));
#if ROLD_HAVE_MPI
  if (mpi_ && size_ > 1) {
    uint64_t len = text.size();
    ROLD_RETURN_IF_ERROR(mpi_status(MPI_Bcast(&len, 1, MPI_UINT64_T, root, MPI_COMM_WORLD), "MPI_Bcast(size)"));
    if (rank_ != root) text.assign(size_t(len), '\0');
    constexpr uint64_t kMax = uint64_t(INT_MAX);
    for (uint64_t i = 0; i < len; i += kMax) {
      const int count = int(std::min(kMax, len - i));
      ROLD_RETURN_IF_ERROR(mpi_status(MPI_Bcast(text.data() + i, count, MPI_CHAR, root, MPI_COMM_WORLD), "MPI_Bcast"));
    }
  }
#endif
  return Status();
}

Result<std::vector<std::string>> Comm::gather(const std::string& text, int root) {
  if (root < 0 || root >= size_)
    return invalid_argument("gather root " + std::to_string(root) + " is not a rank of " + std::to_string(size_));
#if ROLD_HAVE_MPI
  if (mpi_ && size_ > 1) {
    if (text.size() > size_t(INT_MAX)) return invalid_argument("gather: a rank's text is larger than 2 GiB");
    int len = int(text.size());
    std::vector<int> lens(rank_ == root ? size_ : 0), offsets;
    ROLD_RETURN_IF_ERROR(
        mpi_status(MPI_Gather(&len, 1, MPI_INT, lens.data(), 1, MPI_INT, root, MPI_COMM_WORLD), "MPI_Gather(size)"));
    std::string all;
    if (rank_ == root) {
      int64_t total = 0;
      for (int l : lens) {
        offsets.push_back(int(total));
        total += l;
      }
      if (total > int64_t(INT_MAX)) return invalid_argument("gather: the texts add up to more than 2 GiB");
      all.resize(size_t(total));
    }
    ROLD_RETURN_IF_ERROR(mpi_status(MPI_Gatherv(text.data(), len, MPI_CHAR, all.data(), lens.data(), offsets.data(),
                                                MPI_CHAR, root, MPI_COMM_WORLD),
                                    "MPI_Gatherv"));
    std::vector<std::string> out;
    for (size_t r = 0; r < lens.size(); ++r) out.push_back(all.substr(size_t(offsets[r]), size_t(lens[r])));
    return out;
  }
#endif
  return std::vector<std::string>{text};
}

void Comm::abort(int code) {
  std::fflush(stdout);
  std::fflush(stderr);
#if ROLD_HAVE_MPI
  if (mpi_) MPI_Abort(MPI_COMM_WORLD, code);
#endif
  std::_Exit(code);
}

}  // namespace rold::shards
