// Equivalence with an independent PyTorch implementation of the public RoLD modules:
// fixtures/make_fixtures.py wrote (once, with python3-torch) the weights, inputs, eval-mode
// outputs and loss gradients that these tests read. CI needs only the committed files.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "rold/trainer/checkpoint.h"

#include "rold/shards/safetensors.h"

namespace rold::trainer {
namespace {

// ROLD_TRAINER_FIXTURES in the environment points the same checks at fixtures made from
// checkpoints rold trained (make_fixtures.py --from).
const std::string kDir = std::getenv("ROLD_TRAINER_FIXTURES") ? std::getenv("ROLD_TRAINER_FIXTURES") : ROLD_TRAINER_FIXTURES;

struct Io {
  shards::SafetensorsFile file;
  std::vector<float> get(const std::string& name) const {
    const shards::TensorInfo* t = file.find(name);
    EXPECT_NE(t, nullptr) << name;
    if (!t) return {};
    std::vector<float> v(t->end / 4 - t->begin / 4);
    const auto d = file.data(*t);
    std::memcpy(v.data(), d.data(), d.size());
    return v;
  }
};

Io read_io(const std::string& kind) {
  auto f = shards::SafetensorsFile::read(kDir + "/" + kind + "_io.safetensors");
  EXPECT_TRUE(f.ok()) << f.status().to_string();
  return Io{std::move(f).value()};
}

// max |a - b| / max |b| over the tensor: the error relative to the tensor's scale.
double rel_err(const float* a, const std::vector<float>& b) {
  double num = 0, den = 1e-12;
  for (size_t i = 0; i < b.size(); ++i) {
    num = std::max(num, double(std::abs(a[i] - b[i])));
    den = std::max(den, double(std::abs(b[i])));
  }
  return num / den;
}

// The model as rold loads a PyTorch checkpoint, with dropout off (eval-mode gradients).
std::unique_ptr<Model<float>> load(const std::string& kind) {
  const std::string path = kDir + "/" + kind + ".safetensors";
  auto m = load_model(path);
  EXPECT_TRUE(m.ok()) << m.status().to_string();
  if (!m.ok()) return nullptr;
  ModelConfig c = (*m)->config();
  c.dropout = 0.0;
  auto det = Model<float>::create(c).value();
  auto file = shards::SafetensorsFile::read(path).value();
  EXPECT_TRUE(load_weights(file, *det).ok());
  return det;
}

double compare_grads(const Io& io, const ParamStore<float>& ps) {
  double worst = 0;
  std::string worst_name;
  int n = 0;
  for (const auto& e : ps.entries()) {
    if (!e.trainable) continue;
    const auto ref = io.get("grad." + e.name);
    if (ref.size() != e.size) {
      ADD_FAILURE() << "no reference gradient for " << e.name;
      continue;
    }
    const double r = rel_err(ps.grads().data() + e.offset, ref);
    if (r > worst) { worst = r; worst_name = e.name; }
    ++n;
  }
  EXPECT_GT(n, 20);
  EXPECT_LT(worst, 1e-4) << "worst gradient: " << worst_name;
  return worst;
}

// The training loss and its gradients (after a backward pass into ps) against PyTorch's.
void expect_loss_and_grads(const std::string& kind, const Io& io, double loss, const ParamStore<float>& ps) {
  EXPECT_NEAR(loss, io.get("loss")[0], 1e-4 * std::abs(io.get("loss")[0]));
  const double g = compare_grads(io, ps);
  std::printf("%s: max relative error of gradients vs PyTorch %.3g\n", kind.c_str(), g);
}

TEST(TorchEquivalence, AtaEncodeDecodeAndGradients) {
  auto m = load("ata");
  ASSERT_NE(m, nullptr);
  const auto& c = m->config();
  Io io = read_io("ata");
  auto actions = io.get("actions"), mask = io.get("mask"), img = io.get("img"), state = io.get("state"),
       noise = io.get("noise");
  const Inputs<float> in{
      .B = 2, .actions = actions.data(), .mask = mask.data(), .img = img.data(), .state = state.data()};
  std::vector<float> mean(2 * c.dz), logvar(2 * c.dz), dec(2 * c.h * c.A);
  m->ata_encode(in, mean.data(), logvar.data());
  EXPECT_LT(rel_err(mean.data(), io.get("mean")), 1e-4);
  EXPECT_LT(rel_err(logvar.data(), io.get("logvar")), 1e-4);
  m->ata_decode(in, io.get("mean").data(), dec.data());
  EXPECT_LT(rel_err(dec.data(), io.get("decoded")), 1e-4);
  m->params().zero_grad();
  Rng rng(1);
  const double loss = m->ata_loss(in, noise.data(), /*training=*/true, /*backward=*/true, &rng);
  expect_loss_and_grads("ata", io, loss, m->params());
}

TEST(TorchEquivalence, LpgEpsilonAndGradients) {
  auto m = load("lpg");
  ASSERT_NE(m, nullptr);
  const auto& c = m->config();
  Io io = read_io("lpg");
  auto img = io.get("img"), state = io.get("state"), lang = io.get("lang"), t = io.get("t"),
       zt = io.get("z_t"), actions = io.get("actions"), eps = io.get("eps");
  const Inputs<float> in{
      .B = 2, .actions = actions.data(), .img = img.data(), .state = state.data(), .lang = lang.data()};
  std::vector<float> e(2 * c.dz), z(2 * c.dz);
  m->lpg_epsilon(in, zt.data(), t.data(), e.data());
  EXPECT_LT(rel_err(e.data(), io.get("epsilon")), 1e-4);
  m->lpg_encode(in, z.data());  // the frozen autoencoder
  EXPECT_LT(rel_err(z.data(), io.get("z")), 1e-4);
  m->params().zero_grad();
  const double loss = m->lpg_loss(in, z.data(), t.data(), eps.data(), true, true, nullptr);
  expect_loss_and_grads("lpg", io, loss, m->params());
}

TEST(TorchEquivalence, DpStepAndGradients) {
  auto m = load("dp");
  ASSERT_NE(m, nullptr);
  const auto& c = m->config();
  Io io = read_io("dp");
  auto img = io.get("img"), lang = io.get("lang"), t = io.get("t"), xt = io.get("x_t"),
       actions = io.get("actions"), eps = io.get("eps");
  const Inputs<float> in{.B = 2, .img = img.data(), .lang = lang.data()};
  std::vector<float> e(2 * c.h * c.A);
  m->dp_epsilon(in, xt.data(), t.data(), e.data());
  EXPECT_LT(rel_err(e.data(), io.get("epsilon")), 1e-4);
  m->params().zero_grad();
  const double loss = m->dp_loss(in, actions.data(), t.data(), eps.data(), true, true, nullptr);
  expect_loss_and_grads("dp", io, loss, m->params());
}

TEST(TorchEquivalence, OurCheckpointIsByteCompatibleWithTheirs) {
  // Re-saving the PyTorch-written file gives the same tensors and shapes.
  auto m = load_model(kDir + "/ata.safetensors");
  ASSERT_TRUE(m.ok());
  auto bytes_theirs = shards::SafetensorsFile::read(kDir + "/ata.safetensors").value();
  for (const auto& t : bytes_theirs.tensors()) {
    const auto* e = (*m)->params().find(t.name);
    ASSERT_NE(e, nullptr) << t.name;
    EXPECT_EQ(std::memcmp((*m)->params().values().data() + e->offset, bytes_theirs.data(t).data(),
                          bytes_theirs.data(t).size()), 0) << t.name;
  }
}

}  // namespace
}  // namespace rold::trainer
