#include "rold/trainer/train.h"

#include <cmath>
#include <cstring>

namespace rold::trainer {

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
  if (opt_.ema_decay > 0) ema_.update(ps.values().data(), opt_.ema_decay);
  return norm;
}

Status init_lpg_from_ata(Model<float>& lpg, const Model<float>& ata) {
  const ModelConfig &l = lpg.config(), &a = ata.config();
  if (l.kind != "lpg" && l.kind != "lpg_regress") return invalid_argument("target is not an LPG");
  if (a.kind != "ata") return invalid_argument("source is not an ATA (kind '" + a.kind + "')");
  auto& ps = lpg.params();
  const auto& src = ata.params();
  std::string problems;
  for (const auto& e : src.entries()) {
    const auto* t = ps.find("autoencoder." + e.name);
    if (!t || t->shape != e.shape) problems += "\n  autoencoder." + e.name;
  }
  if (!problems.empty())
    return invalid_argument("the ATA does not fit this LPG's autoencoder:" + problems);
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
