// trainer/src/checkpoint.cc: model and optimizer round trips, and the loader's report of
// every name/shape/dtype mismatch.
#include "rold/trainer/checkpoint.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "rold/shards/safetensors.h"
#include "trainer/model_testing.h"

namespace rold::trainer {
namespace {

ModelConfig cfg(ModelKind kind) {
  return testing_support::one_layer_config(kind, {.d = 16, .heads = 2, .dz = 4, .h = 4, .F = 16, .T = 8});
}

std::string tmp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("rold_ckpt_" + std::to_string(::getpid()) + "_" + name)).string();
}

TEST(Checkpoint, ModelRoundTrip) {
  for (ModelKind kind : {ModelKind::kAta, ModelKind::kLpg, ModelKind::kDp}) {
    auto m = Model<float>::create(cfg(kind), 7).value();
    const std::string p = tmp_path(std::string(model_kind_name(kind)) + ".safetensors");
    ASSERT_TRUE(save_model(p, *m).ok());
    auto back = load_model(p);
    ASSERT_TRUE(back.ok()) << back.status().to_string();
    EXPECT_EQ((*back)->config().to_json(), m->config().to_json());
    EXPECT_EQ((*back)->params().values(), m->params().values());
    std::remove(p.c_str());
  }
}

TEST(Checkpoint, ReportsEveryMismatch) {
  auto m = Model<float>::create(cfg(ModelKind::kAta), 7).value();
  std::vector<shards::TensorRef> refs;
  std::vector<float> junk(100000, 0.f);
  const auto& ps = m->params();
  for (const auto& e : ps.entries()) {
    if (e.name == "cls") continue;  // missing
    std::vector<int64_t> shape = e.shape;
    std::string dtype = "F32";
    size_t bytes = e.size * 4;
    if (e.name == "z_up.weight") shape = {shape[1], shape[0]};  // wrong shape
    if (e.name == "action_head.bias") {
      dtype = "F16";
      bytes = e.size * 2;
    }  // wrong dtype
    refs.push_back({e.name, dtype, shape, std::string_view(reinterpret_cast<const char*>(junk.data()), bytes)});
  }
  refs.push_back({"extra.weight", "F32", {2}, std::string_view(reinterpret_cast<const char*>(junk.data()), 8)});
  auto bytes = shards::serialize_safetensors(refs, {{"config", m->config().to_json()}});
  ASSERT_TRUE(bytes.ok());
  auto file = shards::SafetensorsFile::parse(*bytes);
  ASSERT_TRUE(file.ok());
  const AlignedVector<float> before = m->params().values();
  Status st = load_weights(*file, *m);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.code(), StatusCode::kDataError);
  const std::string msg = st.message();
  EXPECT_NE(msg.find("4 tensor mismatch(es)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("missing tensor 'cls' [1, 16]"), std::string::npos) << msg;
  EXPECT_NE(msg.find("tensor 'z_up.weight' has shape [4, 16], expected [16, 4]"), std::string::npos) << msg;
  EXPECT_NE(msg.find("tensor 'action_head.bias' has dtype F16, expected F32"), std::string::npos) << msg;
  EXPECT_NE(msg.find("unexpected tensor 'extra.weight' [2]"), std::string::npos) << msg;
  EXPECT_EQ(m->params().values(), before);  // nothing copied
}

TEST(Checkpoint, MissingConfigIsAnError) {
  const float a[1] = {1.f};
  const std::string p = tmp_path("noconfig.safetensors");
  ASSERT_TRUE(
      shards::write_safetensors(p, {{"x", "F32", {1}, std::string_view(reinterpret_cast<const char*>(a), 4)}}, {}).ok());
  auto r = load_model(p);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().to_string().find("config"), std::string::npos);
  std::remove(p.c_str());
}

TEST(Checkpoint, OptimizerRoundTrip) {
  auto m = Model<float>::create(cfg(ModelKind::kLpg), 7).value();
  const auto& ps = m->params();
  AdamOptions o;
  o.weight_decay = 0.01;
  Adam adam(ps.num_trainable(), o);
  for (size_t i = 0; i < adam.m().size(); ++i) {
    adam.m()[i] = float(i % 13);
    adam.v()[i] = float(i % 7);
  }
  adam.set_steps(1234);
  const std::string p = tmp_path("optim.safetensors");
  ASSERT_TRUE(save_optimizer(p, ps, adam).ok());
  auto file = shards::SafetensorsFile::read(p);
  ASSERT_TRUE(file.ok());
  EXPECT_NE(file->find("exp_avg.denoiser.ln.weight"), nullptr);
  EXPECT_EQ(file->find("exp_avg.autoencoder.cls"), nullptr);  // frozen: no state
  Adam back;
  ASSERT_TRUE(load_optimizer(p, ps, &back).ok());
  EXPECT_EQ(back.steps(), 1234);
  EXPECT_EQ(back.m(), adam.m());
  EXPECT_EQ(back.v(), adam.v());
  EXPECT_DOUBLE_EQ(back.options().weight_decay, 0.01);
  // with an EMA of the weights
  Ema ema;
  ema.init(ps.values().data(), ps.num_trainable());
  ema.shadow()[3] = 42.f;
  ASSERT_TRUE(save_optimizer(p, ps, adam, &ema).ok());
  Ema ema_back;
  ASSERT_TRUE(load_optimizer(p, ps, &back, &ema_back).ok());
  EXPECT_EQ(ema_back.shadow(), ema.shadow());
  ASSERT_TRUE(save_optimizer(p, ps, adam).ok());
  EXPECT_FALSE(load_optimizer(p, ps, &back, &ema_back).ok());  // asked for an EMA the file lacks
  // a different model does not accept this state
  auto other = Model<float>::create(cfg(ModelKind::kAta), 7).value();
  EXPECT_FALSE(load_optimizer(p, other->params(), &back).ok());
  std::remove(p.c_str());
}

}  // namespace
}  // namespace rold::trainer
