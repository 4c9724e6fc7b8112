#include "rold/trainer/train.h"

#include <algorithm>
#include <cassert>
#include <chrono>
#include <cmath>
#include <cstring>

#include <Eigen/Core>

// OpenBLAS's thread control, when the BLAS behind libblas.so is OpenBLAS.
extern "C" void openblas_set_num_threads(int) __attribute__((weak));

namespace rold::trainer {

void set_compute_threads(int n) {
  n = std::max(1, n);
  Eigen::setNbThreads(n);
  if (openblas_set_num_threads) openblas_set_num_threads(n);
}

Optimizer::Optimizer(const ParamStore<float>& ps, const StepOptions& opt)
    : opt_(opt), adam_(ps.num_trainable(), opt.adam) {
  if (opt_.ema_decay > 0) ema_.init(ps.values().data(), ps.num_trainable());
}

double Optimizer::lr() const {
  return cosine_lr(adam_.steps(), opt_.warmup, opt_.total, opt_.peak_lr, opt_.min_lr);
}

double Optimizer::step(ParamStore<float>& ps) {
  const size_t n = ps.num_trainable();
  double norm = 0;
  if (opt_.clip_norm > 0) {
    norm = clip_grad_norm(ps.grads().data(), n, opt_.clip_norm);
  } else {
    for (size_t i = 0; i < n; ++i) norm += double(ps.grads()[i]) * ps.grads()[i];
    norm = std::sqrt(norm);
  }
  // cosine_lr(0) is 0 with warm-up; step s uses the rate of s + 1 so the first step moves.
  const double rate = cosine_lr(adam_.steps() + 1, opt_.warmup, opt_.total, opt_.peak_lr, opt_.min_lr);
  adam_.step(ps.values().data(), ps.grads().data(), rate);
  if (opt_.ema_decay > 0) {
    const double warm = 1.0 - std::pow(double(adam_.steps()), -0.75);  // t = steps() - 1 earlier steps
    ema_.update(ps.values().data(), std::min(opt_.ema_decay, warm));
  }
  return norm;
}

DataParallel::DataParallel(Model<float>& model, int threads, shards::Comm* comm)
    : model_(model), team_(std::max(1, threads)), comm_(comm && comm->size() > 1 ? comm : nullptr) {
  for (int t = 1; t < team_.size(); ++t) {
    auto r = Model<float>::create(model.config());
    assert(r.ok());  // the model itself was made from this configuration
    replicas_.push_back(std::move(r).value());
  }
}

std::pair<int, int> DataParallel::rank_rows(int B) const {
  if (!comm_) return {0, B};
  const int64_t r = comm_->rank(), n = comm_->size();
  return {int(int64_t(B) * r / n), int(int64_t(B) * (r + 1) / n)};
}

Result<DataParallel::Losses> DataParallel::run(int B, Rng& rng, bool backward, const Slice& f) {
  const std::pair<int, int> rr = rank_rows(B);
  const int r0 = rr.first, rows = rr.second - rr.first;  // (clang 14 cannot capture a structured binding)
  if (rows == 0 && backward)
    return invalid_argument("a batch of " + std::to_string(B) + " rows leaves rank " + std::to_string(comm_->rank()) +
                            " of " + std::to_string(ranks()) + " without a row to train on");
  const int n = std::clamp(rows, 1, size());  // every replica used gets a row at least
  std::vector<Losses> part(n);
  std::vector<Rng> rngs(n, rng);
  auto& values = model_.params().values();
  team_.run([&](int t) {
    if (t >= n || rows == 0) return;
    Model<float>& m = t == 0 ? model_ : *replicas_[t - 1];
    if (t > 0) {
      auto& ps = m.params();
      assert(ps.values().size() == values.size());
      std::memcpy(ps.values().data(), values.data(), values.size() * sizeof(float));
      if (backward) ps.zero_grad();
    }
    part[t] = f(m, r0 + int(int64_t(rows) * t / n), r0 + int(int64_t(rows) * (t + 1) / n), rngs[t]);
  });
  rng = rngs[0];
  if (backward && n > 1) {
    float* g = model_.params().grads().data();
    const size_t N = model_.params().num_trainable();
    team_.run([&](int t) {  // each member sums its part of the buffer, replicas in order
      const size_t i0 = N * t / size(), i1 = N * (t + 1) / size();
      for (int r = 1; r < n; ++r) {
        const float* gr = replicas_[r - 1]->params().grads().data();
        for (size_t i = i0; i < i1; ++i) g[i] += gr[i];
      }
    });
  }
  Losses sum;
  for (const auto& p : part) {
    sum.loss += p.loss;
    sum.mse += p.mse;
    sum.kl += p.kl;
    sum.vq += p.vq;
    sum.ce += p.ce;
    sum.accuracy += p.accuracy;
  }
  stats_ = {};
  if (comm_) {  // one level above the threads' sum: the ranks'
    const auto t0 = std::chrono::steady_clock::now();
    if (backward) {
      float* g = model_.params().grads().data();
      const size_t N = model_.params().num_trainable();
      for (size_t i = 0; i < N; i += bucket_) {
        const size_t len = std::min(bucket_, N - i);
        ROLD_RETURN_IF_ERROR(comm_->allreduce_sum(g + i, len));
        stats_.allreduce_bytes += len * sizeof(float);
        ++stats_.messages;
      }
    }
    double l[6] = {sum.loss, sum.mse, sum.kl, sum.vq, sum.ce, sum.accuracy};
    ROLD_RETURN_IF_ERROR(comm_->allreduce_sum(l, 6));
    stats_.allreduce_bytes += sizeof l;
    ++stats_.messages;
    sum = {l[0], l[1], l[2], l[3], l[4], l[5]};
    stats_.allreduce_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  return sum;
}

Status init_lpg_from_ata(Model<float>& lpg, const Model<float>& ata) {
  const ModelConfig &l = lpg.config(), &a = ata.config();
  if (!is_lpg(l.kind)) return invalid_argument("target is not an LPG");
  if (a.kind != ModelKind::kAta)
    return invalid_argument(std::string("source is not an ATA (kind '") + model_kind_name(a.kind) + "')");
  auto& ps = lpg.params();
  const auto& src = ata.params();
  std::string problems;
  for (const auto& e : src.entries()) {
    const auto* t = ps.find("autoencoder." + e.name);
    if (!t || t->shape != e.shape) problems += "\n  autoencoder." + e.name;
  }
  if (!problems.empty()) return invalid_argument("the ATA does not fit this LPG's autoencoder:" + problems);
  for (const auto& e : src.entries()) {
    const auto* t = ps.find("autoencoder." + e.name);
    std::memcpy(ps.values().data() + t->offset, src.values().data() + e.offset, e.size * sizeof(float));
    if (e.name.rfind("img_emb.", 0) == 0 || e.name.rfind("low_dim_emb.", 0) == 0) {
      const auto* own = ps.find(e.name);
      if (own && own->shape == e.shape)
        std::memcpy(ps.values().data() + own->offset, src.values().data() + e.offset, e.size * sizeof(float));
    }
  }
  return Status();
}

}  // namespace rold::trainer
