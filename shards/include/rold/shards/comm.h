// The process group of a job started by an MPI launcher (mpirun, srun): a thin wrapper over
// MPI_COMM_WORLD for the few collectives rold uses (data-parallel training's gradient sum,
// stop flags, the checkpoint rank 0 resolves, partitioned ingest's statistics).
//
// MPI is optional at build time (CMake ROLD_MPI). Without it, and in a process that no MPI
// launcher started, the same API is a one-process group: rank 0 of 1, every collective the
// identity. MPI_Init_thread (MPI_THREAD_FUNNELED: only the thread that called world() calls
// MPI) runs on the first Comm::world() only when the environment names a launcher
// (launched_by_mpi()), so plain `rold train`, the tests and every other command never start
// MPI; MPI_Finalize runs at exit. MPI errors come back as Status (kInternal) with MPI's
// message; a rank that cannot go on calls abort(), which ends every rank of the job.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "rold/shards/status.h"

namespace rold::shards {

// True when rold was built with MPI (ROLD_MPI and an MPI library found).
bool mpi_built_in();

// True when the environment says an MPI launcher started this process: Open MPI's mpirun
// (OMPI_COMM_WORLD_SIZE), a PMI or PMIx launcher (PMI_SIZE, PMIX_RANK), or Slurm's srun with
// more than one task and PMI present (SLURM_PROCID, SLURM_NTASKS > 1, PMI_FD or
// PMIX_NAMESPACE). Independent of mpi_built_in().
bool launched_by_mpi();

class Comm {
 public:
  // The job's group. The first call initialises MPI when built in and launched_by_mpi();
  // when MPI was launched but not built in, the group has one process and warning() says so.
  static Comm& world();

  int rank() const { return rank_; }
  int size() const { return size_; }
  bool is_root() const { return rank_ == 0; }
  bool uses_mpi() const { return mpi_; }
  // A sentence for the log when the launcher and the build disagree ("" when they agree).
  const std::string& warning() const { return warning_; }

  Status barrier();
  // In-place sums over every rank (counts larger than INT_MAX go in several messages). Every
  // rank gets the same bits: MPI reduces in an order fixed by the group's size and the count.
  Status allreduce_sum(float* data, size_t n);
  Status allreduce_sum(double* data, size_t n);
  // The largest of every rank's value, on every rank (stop flags: 0 or 1).
  Result<int> allreduce_max(int value);
  // root's text, on every rank.
  Status broadcast(std::string& text, int root);
  // Every rank's text in rank order on root; the other ranks get an empty vector.
  Result<std::vector<std::string>> gather(const std::string& text, int root);
  // Ends the whole job with exit status `code` (MPI_Abort; std::_Exit in a one-process group).
  [[noreturn]] void abort(int code);

 private:
  Comm();
  template <typename T>
  Status sum_over_ranks(T* data, size_t n);
  int rank_ = 0, size_ = 1;
  bool mpi_ = false;
  std::string warning_;
};

}  // namespace rold::shards
