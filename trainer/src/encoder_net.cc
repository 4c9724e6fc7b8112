#include "encoder_net.h"

#include <algorithm>
#include <cmath>
#include <thread>

#include "rold/shards/safetensors.h"

namespace rold::trainer {

template <class T>
void EncoderActs<T>::resize(const EncoderArch& a, int n) {
  N = n;
  const size_t S = a.input, M = a.maps(), K = a.keypoints, G = a.grid, HW = M * M;
  x.resize(n * S * S * 3);
  col1.resize(n * HW * 25 * 3);
  a1.resize(n * HW * a.c1);
  r1.resize(a1.size());
  col2.resize(n * HW * 9 * a.c1);
  a2.resize(n * HW * a.c2);
  r2.resize(a2.size());
  col3.resize(n * HW * 9 * a.c2);
  a3.resize(n * HW * K);
  probs.resize(n * K * HW);
  kp.resize(n * 2 * K);
  pool.resize(n * G * G * K);
  feature.resize(n * size_t(a.feature_dim()));
  dfeature.resize(feature.size());
  dkp.resize(kp.size());
  dpool.resize(pool.size());
  da3.resize(a3.size());
  dr2.resize(r2.size());
  da2.resize(a2.size());
  dr1.resize(r1.size());
  da1.resize(a1.size());
  dcol.resize(std::max({col1.size(), col2.size(), col3.size()}));
}

template <class T>
void EncoderNet<T>::declare(ParamStore<T>& ps, const EncoderArch& arch) {
  arch_ = arch;
  const int64_t K = arch.keypoints;
  ids.w1 = ps.declare("conv1.w", {arch.c1, 5 * 5 * 3});
  ids.b1 = ps.declare("conv1.b", {arch.c1});
  ids.w2 = ps.declare("conv2.w", {arch.c2, 3 * 3 * int64_t(arch.c1)});
  ids.b2 = ps.declare("conv2.b", {arch.c2});
  ids.w3 = ps.declare("conv3.w", {K, 3 * 3 * int64_t(arch.c2)});
  ids.b3 = ps.declare("conv3.b", {K});
  ids.alpha = ps.declare("ssm.alpha", {1});
}

template <class T>
void EncoderNet<T>::init(ParamStore<T>& ps, Rng& rng) const {
  for (auto [w, b] : {std::pair{ids.w1, ids.b1}, std::pair{ids.w2, ids.b2}, std::pair{ids.w3, ids.b3}}) {
    const auto& e = ps.entries()[w];
    const double bound = std::sqrt(6.0 / double(e.shape[1]));
    T* p = ps.value(w);
    for (size_t i = 0; i < e.size; ++i) p[i] = T((2 * rng.uniform() - 1) * bound);
    std::fill(ps.value(b), ps.value(b) + ps.entries()[b].size, T(0));
  }
  *ps.value(ids.alpha) = T(1);
}

template <class T>
size_t EncoderNet<T>::param_count(const ParamStore<T>& ps) const {
  const auto& e = ps.entries()[ids.alpha];
  return e.offset + e.size;  // declared first and all trainable: a prefix
}

template <class T>
ConvShape EncoderNet<T>::conv1(int n) const {
  return {n, arch_.input, arch_.input, 3, arch_.c1, 5, 2, 2};
}
template <class T>
ConvShape EncoderNet<T>::conv2(int n) const {
  return {n, arch_.maps(), arch_.maps(), arch_.c1, arch_.c2, 3, 1, 1};
}
template <class T>
ConvShape EncoderNet<T>::conv3(int n) const {
  return {n, arch_.maps(), arch_.maps(), arch_.c2, arch_.keypoints, 3, 1, 1};
}

template <class T>
void EncoderNet<T>::forward(const ParamStore<T>& ps, EncoderActs<T>& a) const {
  const int n = a.N, M = arch_.maps(), K = arch_.keypoints, G = arch_.grid, D = arch_.feature_dim();
  conv2d_forward(a.a1.data(), a.col1.data(), a.x.data(), ps.value(ids.w1), ps.value(ids.b1), conv1(n));
  relu_forward(a.r1.data(), a.a1.data(), a.a1.size());
  conv2d_forward(a.a2.data(), a.col2.data(), a.r1.data(), ps.value(ids.w2), ps.value(ids.b2), conv2(n));
  relu_forward(a.r2.data(), a.a2.data(), a.a2.size());
  conv2d_forward(a.a3.data(), a.col3.data(), a.r2.data(), ps.value(ids.w3), ps.value(ids.b3), conv3(n));
  spatial_softmax_forward(a.kp.data(), a.probs.data(), a.a3.data(), *ps.value(ids.alpha), n, M, M, K);
  avgpool_forward(a.pool.data(), a.a3.data(), n, M, M, K, G);
  for (int i = 0; i < n; ++i) {
    T* f = a.feature.data() + size_t(i) * D;
    std::copy_n(a.kp.data() + size_t(i) * 2 * K, 2 * K, f);
    std::copy_n(a.pool.data() + size_t(i) * G * G * K, G * G * K, f + 2 * K);
  }
}

template <class T>
void EncoderNet<T>::backward(const ParamStore<T>& ps, EncoderActs<T>& a, T* grads) const {
  const int n = a.N, M = arch_.maps(), K = arch_.keypoints, G = arch_.grid, D = arch_.feature_dim();
  auto g = [&](size_t id) { return grads + ps.entries()[id].offset; };
  for (int i = 0; i < n; ++i) {
    const T* f = a.dfeature.data() + size_t(i) * D;
    std::copy_n(f, 2 * K, a.dkp.data() + size_t(i) * 2 * K);
    std::copy_n(f + 2 * K, G * G * K, a.dpool.data() + size_t(i) * G * G * K);
  }
  std::fill(a.da3.begin(), a.da3.end(), T(0));
  spatial_softmax_backward(a.da3.data(), g(ids.alpha), a.dkp.data(), a.probs.data(), a.a3.data(),
                           *ps.value(ids.alpha), n, M, M, K);
  avgpool_backward(a.da3.data(), a.dpool.data(), n, M, M, K, G);
  std::fill(a.dr2.begin(), a.dr2.end(), T(0));
  conv2d_backward(a.dr2.data(), g(ids.w3), g(ids.b3), a.da3.data(), a.col3.data(), ps.value(ids.w3), conv3(n),
                  a.dcol.data());
  std::fill(a.da2.begin(), a.da2.end(), T(0));
  relu_backward(a.da2.data(), a.dr2.data(), a.a2.data(), a.a2.size());
  std::fill(a.dr1.begin(), a.dr1.end(), T(0));
  conv2d_backward(a.dr1.data(), g(ids.w2), g(ids.b2), a.da2.data(), a.col2.data(), ps.value(ids.w2), conv2(n),
                  a.dcol.data());
  std::fill(a.da1.begin(), a.da1.end(), T(0));
  relu_backward(a.da1.data(), a.dr1.data(), a.a1.data(), a.a1.size());
  conv2d_backward(static_cast<T*>(nullptr), g(ids.w1), g(ids.b1), a.da1.data(), a.col1.data(), ps.value(ids.w1),
                  conv1(n), a.dcol.data());
}

template <class T>
void encoder_grey_target(const T* x, int S, T* out) {
  const int R = S / 2;
  for (int ry = 0; ry < R; ++ry)
    for (int rx = 0; rx < R; ++rx) {
      T s = 0;
      for (int dy = 0; dy < 2; ++dy)
        for (int dx = 0; dx < 2; ++dx) {
          const T* p = x + ((size_t(2 * ry + dy) * S) + 2 * rx + dx) * 3;
          s += p[0] + p[1] + p[2];
        }
      out[ry * R + rx] = s / T(12);
    }
}

template <class T>
EncoderModel<T>::EncoderModel(const EncoderArch& arch, EncoderObjective objective, int text_dim)
    : arch_(arch), objective_(objective), text_dim_(text_dim) {
  net_.declare(ps_, arch);
  const int64_t K = arch.keypoints, R = arch.maps(), D = arch.feature_dim();
  if (objective == EncoderObjective::kAutoencoder) {
    d1w_ = ps_.declare("dec1.w", {kEncoderDecoderHidden, 2 * K});
    d1b_ = ps_.declare("dec1.b", {kEncoderDecoderHidden});
    d2w_ = ps_.declare("dec2.w", {R * R, kEncoderDecoderHidden});
    d2b_ = ps_.declare("dec2.b", {R * R});
  } else {
    pw_ = ps_.declare("proj.w", {kEncoderProjection, D});
    pb_ = ps_.declare("proj.b", {kEncoderProjection});
    if (text_dim > 0) {
      lw_ = ps_.declare("lang.w", {kEncoderProjection, text_dim});
      lb_ = ps_.declare("lang.b", {kEncoderProjection});
    }
  }
  ps_.finalize();
}

template <class T>
void EncoderModel<T>::init_head(Rng& rng) {
  auto linear = [&](size_t w, size_t b) {
    const auto& e = ps_.entries()[w];
    const double bound = 1.0 / std::sqrt(double(e.shape[1]));  // PyTorch's Linear default
    for (size_t i = 0; i < e.size; ++i) ps_.value(w)[i] = T((2 * rng.uniform() - 1) * bound);
    for (size_t i = 0; i < ps_.entries()[b].size; ++i) ps_.value(b)[i] = T((2 * rng.uniform() - 1) * bound);
  };
  if (objective_ == EncoderObjective::kAutoencoder) {
    linear(d1w_, d1b_);
    linear(d2w_, d2b_);
  } else {
    linear(pw_, pb_);
    if (text_dim_ > 0) linear(lw_, lb_);
  }
}

namespace {
// logits[P, C] = a[P, d] c[C, d]^T / tau
template <class T>
void scaled_products(T* logits, const T* a, const T* c, int P, int C, int d, double tau) {
  for (int i = 0; i < P; ++i)
    for (int j = 0; j < C; ++j) {
      T s = 0;
      for (int k = 0; k < d; ++k) s += a[size_t(i) * d + k] * c[size_t(j) * d + k];
      logits[size_t(i) * C + j] = s / T(tau);
    }
}
// da += dlogits c / tau; dc += dlogits^T a / tau
template <class T>
void scaled_products_backward(T* da, T* dc, const T* dlogits, const T* a, const T* c, int P, int C, int d,
                              double tau) {
  for (int i = 0; i < P; ++i)
    for (int j = 0; j < C; ++j) {
      const T g = dlogits[size_t(i) * C + j] / T(tau);
      if (g == T(0)) continue;
      for (int k = 0; k < d; ++k) {
        da[size_t(i) * d + k] += g * c[size_t(j) * d + k];
        dc[size_t(j) * d + k] += g * a[size_t(i) * d + k];
      }
    }
}
}  // namespace

template <class T>
double EncoderModel<T>::head(const Batch& b, const std::vector<const EncoderActs<T>*>& slices,
                             std::vector<T>* dfeature) {
  const int n = b.n, K = arch_.keypoints, D = arch_.feature_dim(), S = arch_.input;
  feat_.resize(size_t(n) * D);
  {
    size_t at = 0;
    for (const auto* s : slices) {
      std::copy(s->feature.begin(), s->feature.end(), feat_.begin() + at);
      at += s->feature.size();
    }
  }
  dfeature->assign(size_t(n) * D, T(0));
  auto g = [&](size_t id) { return ps_.grad(id); };
  auto v = [&](size_t id) { return ps_.value(id); };
  if (objective_ == EncoderObjective::kAutoencoder) {
    const int H = kEncoderDecoderHidden, RR = arch_.maps() * arch_.maps();
    kp_.resize(size_t(n) * 2 * K);
    for (int i = 0; i < n; ++i) std::copy_n(feat_.data() + size_t(i) * D, 2 * K, kp_.data() + size_t(i) * 2 * K);
    h1_.resize(size_t(n) * H);
    r1_.resize(h1_.size());
    rec_.resize(size_t(n) * RR);
    target_.resize(rec_.size());
    for (int i = 0; i < n; ++i)
      encoder_grey_target(b.images.data() + size_t(i) * S * S * 3, S, target_.data() + size_t(i) * RR);
    linear_forward(h1_.data(), kp_.data(), v(d1w_), v(d1b_), n, 2 * K, H);
    relu_forward(r1_.data(), h1_.data(), h1_.size());
    linear_forward(rec_.data(), r1_.data(), v(d2w_), v(d2b_), n, H, RR);
    drec_.assign(rec_.size(), T(0));
    const double loss = mse_loss(rec_.data(), target_.data(), static_cast<const T*>(nullptr), rec_.size(),
                                 drec_.data(), 1.0);
    dr_.assign(r1_.size(), T(0));
    linear_backward(dr_.data(), g(d2w_), g(d2b_), drec_.data(), r1_.data(), v(d2w_), n, H, RR);
    dh_.assign(h1_.size(), T(0));
    relu_backward(dh_.data(), dr_.data(), h1_.data(), h1_.size());
    dkp_.assign(kp_.size(), T(0));
    linear_backward(dkp_.data(), g(d1w_), g(d1b_), dh_.data(), kp_.data(), v(d1w_), n, 2 * K, H);
    for (int i = 0; i < n; ++i)
      std::copy_n(dkp_.data() + size_t(i) * 2 * K, 2 * K, dfeature->data() + size_t(i) * D);
    return loss;
  }
  // tcn
  const int P = n / 3, Pj = kEncoderProjection;
  proj_.resize(size_t(n) * Pj);
  z_.resize(proj_.size());
  norms_.resize(n);
  linear_forward(proj_.data(), feat_.data(), v(pw_), v(pb_), n, D, Pj);
  l2_normalize_forward(z_.data(), norms_.data(), proj_.data(), n, Pj);
  dz_.assign(z_.size(), T(0));
  const T* za = z_.data();
  const T* zc = z_.data() + size_t(P) * Pj;  // [positives | far], 2P rows
  T* dza = dz_.data();
  T* dzc = dz_.data() + size_t(P) * Pj;
  std::vector<int> target(P);
  for (int i = 0; i < P; ++i) target[i] = i;
  logits_.resize(size_t(P) * 2 * P);
  scaled_products(logits_.data(), za, zc, P, 2 * P, Pj, kEncoderTau);
  dlogits_.assign(logits_.size(), T(0));
  double loss = cross_entropy_loss(logits_.data(), target.data(), P, 2 * P, dlogits_.data(), 1.0);
  scaled_products_backward(dza, dzc, dlogits_.data(), za, zc, P, 2 * P, Pj, kEncoderTau);
  if (text_dim_ > 0) {
    lang_.resize(size_t(P) * Pj);
    u_.resize(lang_.size());
    unorm_.resize(P);
    linear_forward(lang_.data(), b.text.data(), v(lw_), v(lb_), P, text_dim_, Pj);
    l2_normalize_forward(u_.data(), unorm_.data(), lang_.data(), P, Pj);
    logits_.resize(size_t(P) * P);
    scaled_products(logits_.data(), za, u_.data(), P, P, Pj, kEncoderTau);
    for (int i = 0; i < P; ++i)
      for (int j = 0; j < P; ++j)
        if (j != i && b.text_group[j] == b.text_group[i]) logits_[size_t(i) * P + j] = T(-1e9);
    dlogits_.assign(logits_.size(), T(0));
    loss += kEncoderLanguageWeight * cross_entropy_loss(logits_.data(), target.data(), P, P, dlogits_.data(),
                                                        kEncoderLanguageWeight);
    du_.assign(u_.size(), T(0));
    scaled_products_backward(dza, du_.data(), dlogits_.data(), za, u_.data(), P, P, Pj, kEncoderTau);
    dlang_.assign(lang_.size(), T(0));
    l2_normalize_backward(dlang_.data(), du_.data(), u_.data(), unorm_.data(), P, Pj);
    linear_backward(static_cast<T*>(nullptr), g(lw_), g(lb_), dlang_.data(), b.text.data(), v(lw_), P, text_dim_, Pj);
  }
  dproj_.assign(proj_.size(), T(0));
  l2_normalize_backward(dproj_.data(), dz_.data(), z_.data(), norms_.data(), n, Pj);
  linear_backward(dfeature->data(), g(pw_), g(pb_), dproj_.data(), feat_.data(), v(pw_), n, D, Pj);
  return loss;
}

template <class T>
double EncoderModel<T>::step(const Batch& b, int threads) {
  const int S = arch_.input, D = arch_.feature_dim();
  threads = std::max(1, std::min(threads, b.n));
  slices_.resize(threads);
  slice_grads_.resize(threads);
  const size_t enc = net_.param_count(ps_);
  std::vector<int> first(threads + 1, 0);
  for (int s = 0; s < threads; ++s) first[s + 1] = first[s] + b.n / threads + (s < b.n % threads ? 1 : 0);
  auto parallel = [&](auto&& fn) {
    std::vector<std::thread> pool;
    for (int s = 1; s < threads; ++s) pool.emplace_back(fn, s);
    fn(0);
    for (auto& t : pool) t.join();
  };
  parallel([&](int s) {
    EncoderActs<T>& a = slices_[s];
    a.resize(arch_, first[s + 1] - first[s]);
    std::copy_n(b.images.data() + size_t(first[s]) * S * S * 3, a.x.size(), a.x.begin());
    net_.forward(ps_, a);
  });
  ps_.zero_grad();
  std::vector<const EncoderActs<T>*> views;
  for (const auto& a : slices_) views.push_back(&a);
  std::vector<T> dfeature;
  const double loss = head(b, views, &dfeature);
  parallel([&](int s) {
    EncoderActs<T>& a = slices_[s];
    std::copy_n(dfeature.data() + size_t(first[s]) * D, a.dfeature.size(), a.dfeature.begin());
    slice_grads_[s].assign(enc, T(0));
    net_.backward(ps_, a, slice_grads_[s].data());
  });
  T* grads = ps_.grads().data();
  for (int s = 0; s < threads; ++s)
    for (size_t i = 0; i < enc; ++i) grads[i] += slice_grads_[s][i];
  return loss;
}

Status save_image_encoder(const std::string& path, const EncoderModel<float>& model,
                          std::map<std::string, std::string> meta) {
  const auto& ps = model.params();
  const auto& ids = model.net().ids;
  const EncoderArch& a = model.net().arch();
  std::vector<shards::TensorRef> tensors;
  for (size_t id : {ids.w1, ids.b1, ids.w2, ids.b2, ids.w3, ids.b3, ids.alpha}) {
    const auto& e = ps.entries()[id];
    tensors.push_back({e.name, "F32", e.shape,
                       {reinterpret_cast<const char*>(ps.values().data() + e.offset), e.size * sizeof(float)}});
  }
  meta["format"] = "rold-image-encoder";
  meta["version"] = "1";
  meta["architecture"] = kEncoderArchName;
  meta["input_size"] = std::to_string(a.input);
  meta["c1"] = std::to_string(a.c1);
  meta["c2"] = std::to_string(a.c2);
  meta["keypoints"] = std::to_string(a.keypoints);
  meta["grid"] = std::to_string(a.grid);
  meta["output_dim"] = std::to_string(a.feature_dim());
  return shards::write_safetensors(path, tensors, meta);
}

template struct EncoderActs<float>;
template struct EncoderActs<double>;
template class EncoderNet<float>;
template class EncoderNet<double>;
template class EncoderModel<float>;
template class EncoderModel<double>;
template void encoder_grey_target<float>(const float*, int, float*);
template void encoder_grey_target<double>(const double*, int, double*);

}  // namespace rold::trainer
