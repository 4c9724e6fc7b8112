// The process group with several ranks: run by tests/mpi/CMakeLists.txt under
// `mpirun -np N` with ROLD_TEST_RANKS=N; every rank runs every test, in the same order.
#include <cstdlib>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "rold/shards/comm.h"

namespace rold::shards {
namespace {

int expected_ranks() {
  const char* v = std::getenv("ROLD_TEST_RANKS");
  return v ? std::atoi(v) : 0;
}

TEST(CommMpi, TheLauncherStartsMpiWithEveryRank) {
  ASSERT_TRUE(launched_by_mpi());
  Comm& c = Comm::world();
  ASSERT_TRUE(c.uses_mpi()) << c.warning();
  ASSERT_GT(expected_ranks(), 1) << "set ROLD_TEST_RANKS to mpirun's -np";
  EXPECT_EQ(c.size(), expected_ranks());
  EXPECT_GE(c.rank(), 0);
  EXPECT_LT(c.rank(), c.size());
  EXPECT_EQ(c.is_root(), c.rank() == 0);
  EXPECT_TRUE(c.barrier().ok());
}

TEST(CommMpi, SumsArraysOnEveryRank) {
  Comm& c = Comm::world();
  const int r = c.rank(), n = c.size();
  std::vector<float> f(1000);
  std::vector<double> d(3);
  for (size_t i = 0; i < f.size(); ++i) f[i] = float(r + 1) * float(i);
  for (size_t i = 0; i < d.size(); ++i) d[i] = double(r) + 0.5 * double(i);
  ASSERT_TRUE(c.allreduce_sum(f.data(), f.size()).ok());
  ASSERT_TRUE(c.allreduce_sum(d.data(), d.size()).ok());
  const double ranks_plus_one = double(n) * (n + 1) / 2, ranks = double(n) * (n - 1) / 2;
  for (size_t i = 0; i < f.size(); ++i) ASSERT_EQ(f[i], float(ranks_plus_one * double(i))) << i;
  for (size_t i = 0; i < d.size(); ++i) EXPECT_EQ(d[i], ranks + 0.5 * double(i) * n) << i;
  EXPECT_TRUE(c.allreduce_sum(f.data(), 0).ok()) << "an empty array";
}

TEST(CommMpi, MaxOfAStopFlagRaisedOnOneRank) {
  Comm& c = Comm::world();
  auto none = c.allreduce_max(0);
  ASSERT_TRUE(none.ok());
  EXPECT_EQ(*none, 0);
  auto one = c.allreduce_max(c.rank() == c.size() - 1 ? 1 : 0);
  ASSERT_TRUE(one.ok());
  EXPECT_EQ(*one, 1) << "the last rank's flag reaches every rank";
  auto top = c.allreduce_max(10 * c.rank());
  ASSERT_TRUE(top.ok());
  EXPECT_EQ(*top, 10 * (c.size() - 1));
}

TEST(CommMpi, BroadcastsTheRootsText) {
  Comm& c = Comm::world();
  std::string text = c.rank() == 0 ? "/runs/a/step-0000040" : "something else, longer than the root's text";
  ASSERT_TRUE(c.broadcast(text, 0).ok());
  EXPECT_EQ(text, "/runs/a/step-0000040");
  const int last = c.size() - 1;
  std::string from_last = c.rank() == last ? std::string(100000, 'x') : std::string();
  ASSERT_TRUE(c.broadcast(from_last, last).ok());
  EXPECT_EQ(from_last, std::string(100000, 'x'));
  std::string empty = c.rank() == 0 ? "" : "not empty";
  ASSERT_TRUE(c.broadcast(empty, 0).ok());
  EXPECT_EQ(empty, "");
}

TEST(CommMpi, GathersEveryRanksTextInRankOrderOnTheRoot) {
  Comm& c = Comm::world();
  std::string mine = "rank " + std::to_string(c.rank()) + std::string(size_t(c.rank()), '+');
  if (c.rank() == 1) mine.clear();  // an empty part keeps its place
  auto g = c.gather(mine, 0);
  ASSERT_TRUE(g.ok()) << g.status().to_string();
  if (c.rank() == 0) {
    ASSERT_EQ(g->size(), size_t(c.size()));
    for (int r = 0; r < c.size(); ++r)
      EXPECT_EQ((*g)[r], r == 1 ? "" : "rank " + std::to_string(r) + std::string(size_t(r), '+'));
  } else {
    EXPECT_TRUE(g->empty());
  }
}

TEST(CommMpi, ARootOutsideTheGroupIsAnErrorOnEveryRank) {
  Comm& c = Comm::world();
  std::string text = "x";
  Status s = c.broadcast(text, c.size());
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace rold::shards
