// DataParallel over the ranks of an MPI job (trainer/train.h): run by tests/mpi/CMakeLists.txt
// under `mpirun -np N` with ROLD_TEST_RANKS=N. Every rank also computes the whole batch on one
// model of its own (no MPI): the ranks' sum must be that to float rounding, and every rank
// must hold the same bits.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "rold/shards/comm.h"
#include "rold/trainer/train.h"
#include "trainer/data_parallel_testing.h"
#include "trainer/model_testing.h"

namespace rold::trainer {
namespace {

using testing_support::Batch;
using testing_support::slice_loss;

ModelConfig cfg(ModelKind kind) {
  ModelConfig c = testing_support::one_layer_config(kind, {.d = 32, .heads = 4, .dz = 8, .h = 4, .F = 32, .T = 8, .S = 3});
  c.dropout = 0.1;
  if (kind == ModelKind::kAta) c.task_aware = true;
  return c;
}

// 1 when any rank's bytes differ from rank 0's, on every rank.
int differs_from_root(const void* data, size_t bytes) {
  shards::Comm& comm = shards::Comm::world();
  std::string mine(static_cast<const char*>(data), bytes), root = comm.rank() == 0 ? mine : std::string();
  EXPECT_TRUE(comm.broadcast(root, 0).ok());
  auto any = comm.allreduce_max(mine != root ? 1 : 0);
  EXPECT_TRUE(any.ok());
  return any.ok() ? *any : 1;
}

TEST(DataParallelMpi, TheRanksSumIsTheWholeBatchOnEveryRank) {
  shards::Comm& comm = shards::Comm::world();
  ASSERT_TRUE(comm.uses_mpi());
  const char* want = std::getenv("ROLD_TEST_RANKS");
  ASSERT_TRUE(want);
  ASSERT_EQ(comm.size(), std::atoi(want));
  for (ModelKind kind : {ModelKind::kAta, ModelKind::kLpg, ModelKind::kDp, ModelKind::kLisa}) {
    const ModelConfig c = cfg(kind);
    // uneven splits; as many rows as ranks (one each); two threads inside every rank
    for (const auto& [B, threads] : std::vector<std::pair<int, int>>{{7, 1}, {comm.size(), 1}, {11, 2}}) {
      SCOPED_TRACE(model_kind_name(kind) + std::string(" B=") + std::to_string(B) +
                   " threads=" + std::to_string(threads) + " rank=" + std::to_string(comm.rank()));
      Batch bt(c, B, 5);
      testing_support::WholeBatchPass ref(c, bt);

      auto model = Model<float>::create(c, 9).value();
      DataParallel dp(*model, threads, &comm);
      EXPECT_EQ(dp.ranks(), comm.size());
      const std::pair<int, int> rows = dp.rank_rows(B);
      const int r0 = rows.first, r_end = rows.second;
      EXPECT_EQ(r0, B * comm.rank() / comm.size());
      EXPECT_EQ(r_end, B * (comm.rank() + 1) / comm.size());
      Rng r2(21);
      model->params().zero_grad();
      auto run = dp.run(B, r2, true, [&](Model<float>& m, int b0, int b1, Rng& rng) {
        EXPECT_GE(b0, r0);
        EXPECT_LE(b1, r_end) << "a replica computed another rank's rows";
        return slice_loss(m, bt, slice_rows(bt.in, c, b0, b1), b0, rng);
      });
      ASSERT_TRUE(run.ok()) << run.status().to_string();
      testing_support::expect_whole_batch(*run, *model, r2, ref.losses, *ref.one, ref.rng);
      const auto& g2 = model->params().grads();
      EXPECT_EQ(differs_from_root(g2.data(), g2.size() * sizeof(float)), 0) << "the ranks' gradients differ";
      const double l[2] = {run->loss, run->mse};
      EXPECT_EQ(differs_from_root(l, sizeof l), 0) << "the ranks' losses differ";
      const auto& st = dp.last_comm();
      EXPECT_EQ(st.allreduce_bytes, model->params().num_trainable() * sizeof(float) + 6 * sizeof(double));
      EXPECT_EQ(st.messages, 2) << "one bucket of gradients and the losses";
    }
  }
}

TEST(DataParallelMpi, SmallBucketsGiveTheSameSum) {
  shards::Comm& comm = shards::Comm::world();
  const ModelConfig c = cfg(ModelKind::kAta);
  Batch bt(c, 9, 6);
  std::vector<float> grads[2];
  int messages[2] = {0, 0};
  for (int k = 0; k < 2; ++k) {
    auto model = Model<float>::create(c, 9).value();
    DataParallel dp(*model, 1, &comm);
    if (k == 1) dp.set_allreduce_bucket(1000);  // floats
    Rng rng(3);
    model->params().zero_grad();
    ASSERT_TRUE(dp.run(9, rng, true, [&](Model<float>& m, int b0, int b1, Rng& r) {
                    return slice_loss(m, bt, slice_rows(bt.in, c, b0, b1), b0, r);
                  }).ok());
    grads[k].assign(model->params().grads().begin(), model->params().grads().end());
    messages[k] = dp.last_comm().messages;
  }
  EXPECT_EQ(messages[1], int((grads[1].size() + 999) / 1000) + 1);
  // Open MPI picks its reduction algorithm by message size: with 3 or more ranks the order
  // of the additions (and so the last bits) may change with the bucket; with 2, a + b = b + a.
  if (comm.size() == 2) {
    EXPECT_EQ(grads[0], grads[1]) << "two ranks: the same bits whatever the bucketing";
  } else {
    double gmax = 0, dmax = 0;
    for (size_t i = 0; i < grads[0].size(); ++i) {
      gmax = std::max(gmax, double(std::abs(grads[0][i])));
      dmax = std::max(dmax, double(std::abs(grads[0][i] - grads[1][i])));
    }
    EXPECT_LT(dmax, 1e-6 * gmax) << "the bucketing changes the sum beyond rounding";
  }
}

TEST(DataParallelMpi, ARankWithoutRowsCannotTrain) {
  shards::Comm& comm = shards::Comm::world();
  const ModelConfig c = cfg(ModelKind::kAta);
  const int B = comm.size() - 1;  // rank 0 gets no row: [B r / N, B (r + 1) / N) = [0, 0)
  Batch bt(c, B, 6);
  auto model = Model<float>::create(c, 9).value();
  DataParallel dp(*model, 1, &comm);
  Rng rng(3);
  auto f = [&](Model<float>& m, int b0, int b1, Rng& r) {
    return slice_loss(m, bt, slice_rows(bt.in, c, b0, b1), b0, r);
  };
  const std::pair<int, int> rows = dp.rank_rows(B);
  const bool no_rows = rows.first == rows.second;
  EXPECT_EQ(no_rows, comm.rank() == 0);
  if (no_rows) {  // returns before any collective
    auto run = dp.run(B, rng, true, f);
    EXPECT_EQ(run.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(run.status().message().find("without a row to train on"), std::string::npos) << run.status().message();
  }
  // Evaluation (no backward) is fine: the rank without rows adds zeros.
  auto eval = dp.run(B, rng, false, [&](Model<float>& m, int b0, int b1, Rng& r) {
    DataParallel::Losses l;
    l.loss = m.ata_loss(slice_rows(bt.in, c, b0, b1), bt.noise.data() + size_t(b0) * c.dz, false, false, &r);
    return l;
  });
  ASSERT_TRUE(eval.ok()) << eval.status().to_string();
  Rng r1(3);
  auto one = Model<float>::create(c, 9).value();
  const double whole = one->ata_loss(bt.in, bt.noise.data(), false, false, &r1);
  EXPECT_NEAR(eval->loss, whole, 1e-5 * std::abs(whole));
}

}  // namespace
}  // namespace rold::trainer
