// The process group in a process no MPI launcher started: a one-process group (whatever the
// build), and the launcher detection on the environment. Several ranks: tests/mpi/.
#include "rold/shards/comm.h"

#include <cstdlib>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace rold::shards {
namespace {

// Sets variables for one test and puts the environment back as it was.
class EnvScope {
 public:
  void set(const char* name, const char* value) {
    if (!saved_.count(name)) {
      const char* old = std::getenv(name);
      saved_[name] = old ? std::optional<std::string>(old) : std::nullopt;
    }
    if (value)
      ::setenv(name, value, 1);
    else
      ::unsetenv(name);
  }
  ~EnvScope() {
    for (const auto& [name, old] : saved_) {
      if (old)
        ::setenv(name.c_str(), old->c_str(), 1);
      else
        ::unsetenv(name.c_str());
    }
  }

 private:
  std::map<std::string, std::optional<std::string>> saved_;
};

constexpr const char* kLauncherVars[] = {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "SLURM_PROCID",
                                         "SLURM_NTASKS", "PMI_FD", "PMIX_NAMESPACE"};

TEST(Comm, WithoutALauncherIsOneProcessAndNeverStartsMpi) {
  ASSERT_FALSE(launched_by_mpi()) << "run this test outside mpirun/srun";
  Comm& c = Comm::world();
  EXPECT_EQ(&c, &Comm::world());
  EXPECT_EQ(c.rank(), 0);
  EXPECT_EQ(c.size(), 1);
  EXPECT_TRUE(c.is_root());
  EXPECT_FALSE(c.uses_mpi());
  EXPECT_EQ(c.warning(), "");
  EXPECT_TRUE(c.barrier().ok());
}

TEST(Comm, OneProcessCollectivesAreTheIdentity) {
  Comm& c = Comm::world();
  std::vector<float> f = {1.5f, -2.25f, 3e-8f};
  std::vector<double> d = {1.0 / 3, -7.0};
  ASSERT_TRUE(c.allreduce_sum(f.data(), f.size()).ok());
  ASSERT_TRUE(c.allreduce_sum(d.data(), d.size()).ok());
  EXPECT_EQ(f, (std::vector<float>{1.5f, -2.25f, 3e-8f}));
  EXPECT_EQ(d, (std::vector<double>{1.0 / 3, -7.0}));
  auto m = c.allreduce_max(7);
  ASSERT_TRUE(m.ok());
  EXPECT_EQ(*m, 7);
  std::string text = "step-0000010";
  ASSERT_TRUE(c.broadcast(text, 0).ok());
  EXPECT_EQ(text, "step-0000010");
  auto g = c.gather("rank zero", 0);
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(*g, std::vector<std::string>{"rank zero"});
}

TEST(Comm, ARootOutsideTheGroupIsAnError) {
  Comm& c = Comm::world();
  std::string text = "x";
  Status b = c.broadcast(text, 1);
  EXPECT_EQ(b.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(b.message().find("root 1 is not a rank of 1"), std::string::npos) << b.message();
  auto g = c.gather("x", -1);
  EXPECT_EQ(g.status().code(), StatusCode::kInvalidArgument);
}

TEST(Comm, LauncherDetectionReadsTheEnvironment) {
  EnvScope env;
  for (const char* v : kLauncherVars) env.set(v, nullptr);
  EXPECT_FALSE(launched_by_mpi());
  env.set("OMPI_COMM_WORLD_SIZE", "2");
  EXPECT_TRUE(launched_by_mpi()) << "mpirun";
  env.set("OMPI_COMM_WORLD_SIZE", nullptr);
  env.set("PMI_SIZE", "4");
  EXPECT_TRUE(launched_by_mpi()) << "a PMI launcher";
  env.set("PMI_SIZE", nullptr);
  env.set("PMIX_RANK", "0");
  EXPECT_TRUE(launched_by_mpi()) << "a PMIx launcher";
  env.set("PMIX_RANK", nullptr);
  // A Slurm batch step (one task, or no PMI) is not an MPI job: `rold train` in sbatch alone.
  env.set("SLURM_PROCID", "0");
  env.set("SLURM_NTASKS", "1");
  env.set("PMI_FD", "5");
  EXPECT_FALSE(launched_by_mpi()) << "one Slurm task";
  env.set("SLURM_NTASKS", "16");
  EXPECT_TRUE(launched_by_mpi()) << "srun --mpi=pmi2, 16 tasks";
  env.set("PMI_FD", nullptr);
  EXPECT_FALSE(launched_by_mpi()) << "srun --mpi=none: no PMI to initialise from";
  env.set("PMIX_NAMESPACE", "slurm.pmix.1.0");
  EXPECT_TRUE(launched_by_mpi()) << "srun --mpi=pmix";
  env.set("PMIX_NAMESPACE", "");
  EXPECT_FALSE(launched_by_mpi()) << "an empty variable is unset";
}

}  // namespace
}  // namespace rold::shards
