// The trained image encoder's network and its two self-supervised objectives, as
// forward/backward calls of layers.h in order (no autograd). The encoder (the part that is
// frozen and shipped, normalize/src/trained_encoder.cc runs its forward):
//
//   x [N, S, S, 3]  RGB, each value (v / 255 - 0.5) * 4 (trained_encoder_input_value)
//   conv1 5x5 / 2, pad 2, 3 -> c1; ReLU          [N, S/2, S/2, c1]
//   conv2 3x3 / 1, pad 1, c1 -> c2; ReLU         [N, S/2, S/2, c2]
//   conv3 3x3 / 1, pad 1, c2 -> K                [N, S/2, S/2, K]   (no ReLU: the maps' logits)
//   feature = [spatial softmax of conv3 with the learned inverse temperature alpha: (x, y) of
//              each of the K maps, 2K values in [-1, 1]  |  conv3 average-pooled onto a
//              G x G grid, G*G*K values in (gy, gx, k) order]          [N, 2K + G*G*K]
//
// The heads that only training uses:
//   autoencoder (Finn et al. 2016): keypoints (2K) -> Linear 256, ReLU -> Linear R*R, the
//     grey (R = S/2) image: the mean of RGB of each 2x2 block of x; MSE.
//   tcn (R3M-like): proj = l2normalize(Linear 128 of the feature); for P anchors, P near
//     positives (same episode and view, 1..3 steps away) and P far negatives (same episode,
//     far away, or another episode): InfoNCE of anchor i over the columns [positives | far]
//     with target i at temperature tau; plus alignment: InfoNCE of anchor i's proj against
//     l2normalize(Linear 128 of the episodes' instruction embeddings) over the P anchors'
//     instructions (columns with the same instruction as i, other than i, are left out).
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "layers.h"
#include "rold/shards/status.h"
#include "rold/trainer/encoder_train.h"
#include "rold/trainer/tensor.h"

namespace rold::trainer {

inline constexpr int kEncoderDecoderHidden = 256;
inline constexpr int kEncoderProjection = 128;
inline constexpr double kEncoderTau = 0.1;
inline constexpr double kEncoderLanguageWeight = 0.5;

// One slice of a batch through the encoder: activations saved for backward, scratch.
template <class T>
struct EncoderActs {
  int N = 0;
  std::vector<T> x;                  // [N, S, S, 3]
  std::vector<T> col1, a1, r1;       // im2col, conv1 out, ReLU
  std::vector<T> col2, a2, r2;
  std::vector<T> col3, a3;           // conv3 out: the maps
  std::vector<T> probs, kp, pool;    // [N, K, HW], [N, 2K], [N, G, G, K]
  std::vector<T> feature;            // [N, D]
  std::vector<T> dfeature, dkp, dpool, da3, dr2, da2, dr1, da1, dcol;  // backward
  void resize(const EncoderArch& a, int n);
};

// The encoder's parameters in a ParamStore (declared first, so that they are the store's
// first encoder_param_count() values) and its forward/backward.
template <class T>
class EncoderNet {
 public:
  void declare(ParamStore<T>& ps, const EncoderArch& arch);
  // He-uniform weights from rng (conv1, conv2, conv3 in order), zero biases, alpha 1.
  void init(ParamStore<T>& ps, Rng& rng) const;
  const EncoderArch& arch() const { return arch_; }
  size_t param_count(const ParamStore<T>& ps) const;  // values of the encoder's entries

  // a.x (filled by the caller, a.N images) -> a.feature.
  void forward(const ParamStore<T>& ps, EncoderActs<T>& a) const;
  // a.dfeature -> gradients added into grads (laid out as ps.grads(), encoder prefix only).
  void backward(const ParamStore<T>& ps, EncoderActs<T>& a, T* grads) const;

  struct Ids {
    ParamStore<float>::Id w1, b1, w2, b2, w3, b3, alpha;
  } ids{};

 private:
  ConvShape conv1(int n) const;
  ConvShape conv2(int n) const;
  ConvShape conv3(int n) const;
  EncoderArch arch_;
};

// The whole model: encoder + the objective's head, in one store.
template <class T>
class EncoderModel {
 public:
  EncoderModel(const EncoderArch& arch, EncoderObjective objective, int text_dim);
  void init(Rng& rng) { net_.init(ps_, rng); init_head(rng); }

  ParamStore<T>& params() { return ps_; }
  const ParamStore<T>& params() const { return ps_; }
  const EncoderNet<T>& net() const { return net_; }
  EncoderObjective objective() const { return objective_; }
  int text_dim() const { return text_dim_; }

  // A batch of images (for tcn: [anchors P | positives P | far P]) and the objective's targets.
  struct Batch {
    int n = 0;                  // images
    std::vector<T> images;      // [n, S, S, 3]
    std::vector<T> text;        // tcn: [P, text_dim] the anchors' instruction embeddings
    std::vector<int> text_group;  // tcn: [P] equal for equal instructions
  };
  // Zeroes the gradients, runs forward and backward (the encoder split into `threads`
  // slices of the batch, summed in slice order) and returns the loss.
  double step(const Batch& b, int threads);

 private:
  void init_head(Rng& rng);
  double head(const Batch& b, const std::vector<const EncoderActs<T>*>& slices, std::vector<T>* dfeature);

  EncoderArch arch_;
  EncoderObjective objective_;
  int text_dim_;
  ParamStore<T> ps_;
  EncoderNet<T> net_;
  ParamStore<float>::Id d1w_{}, d1b_{}, d2w_{}, d2b_{}, pw_{}, pb_{}, lw_{}, lb_{};
  std::vector<EncoderActs<T>> slices_;
  std::vector<AlignedVector<T>> slice_grads_;
  // head activations
  std::vector<T> feat_, kp_, h1_, r1_, rec_, target_, dkp_, dh_, dr_, drec_;
  std::vector<T> proj_, z_, norms_, dz_, dproj_, lang_, u_, unorm_, du_, dlang_, logits_, dlogits_;
};

// The grey R x R target of the autoencoder: the RGB mean of each 2x2 block of x [S, S, 3].
template <class T>
void encoder_grey_target(const T* x, int S, T* out);

// Writes the encoder's tensors (F32, the names above) and the metadata format
// "rold-image-encoder", version "1", architecture, input_size, c1, c2, keypoints, grid and
// output_dim, plus extra (what it was trained on); atomically.
Status save_image_encoder(const std::string& path, const EncoderModel<float>& model,
                          std::map<std::string, std::string> extra);

}  // namespace rold::trainer
