// The check of the contract: a participant that does not use the client library
// (tests/server/independent, plain C written from server/PROTOCOL.md and the IDL) reads the
// catalog of a `rold serve` process as a late joiner and issues encode requests; the replies
// equal the in-process model's encoder and the malformed request gets the documented error.
#include <cmath>

#include "rold/server/catalog.h"
#include "server/server_testing.h"

namespace rold::server {
namespace {

using namespace testing;

std::vector<float> floats(const nlohmann::json& j) {
  return j.get<std::vector<float>>();
}

TEST(IndependentParticipant, ReadsTheCatalogAndEncodesByTheDocumentedIdl) {
  ASSERT_FALSE(rold_binary().empty()) << "ROLD_BINARY not set";
  std::string root = temp_dir("indep");
  trainer::ModelConfig cfg = tiny_config();
  cfg.S = 3;  // a state input too, so that every tensor of the request is exercised
  std::string first = make_checkpoint(root + "/ckpt", "run", 10, 3, cfg);
  std::string id = make_checkpoint(root + "/ckpt", "run", 20, 4, cfg);
  DdsOptions dds = test_dds("indep");
  ServeProcess server(dds, {"--checkpoints", root + "/ckpt"}, root + "/serve.log");
  ASSERT_TRUE(server.wait_for_log("serving")) << server.log();  // published: we join late
  Catalog expected_catalog(root + "/ckpt");
  std::vector<std::string> problems;
  std::vector<CheckpointMeta> expected = expected_catalog.scan(&problems);
  ASSERT_EQ(expected.size(), 2u);

  nlohmann::json got = run_independent(dds, {"--checkpoint", id}, root + "/independent.json");
  ASSERT_FALSE(got.is_null());
  ASSERT_TRUE(got["matched"].get<bool>()) << got.dump();

  // The catalog, as a late joiner: both checkpoints, as the server's catalog code scans them.
  ASSERT_EQ(got["catalog"].size(), 2u) << got.dump();
  for (const auto& want : expected) {
    const nlohmann::json* entry = nullptr;
    for (const auto& e : got["catalog"])
      if (e["id"] == want.id) entry = &e;
    ASSERT_TRUE(entry) << want.id << " missing: " << got["catalog"].dump();
    EXPECT_EQ((*entry)["model_kind"], trainer::model_kind_name(want.model_kind));
    EXPECT_EQ((*entry)["preset"], want.preset);
    EXPECT_EQ((*entry)["step"], want.step);
    EXPECT_EQ((*entry)["size"], want.size);
    EXPECT_EQ((*entry)["sha256"], want.sha256);
    ASSERT_EQ((*entry)["files"].size(), want.files.size());
    for (size_t i = 0; i < want.files.size(); ++i) {
      EXPECT_EQ((*entry)["files"][i]["name"], want.files[i].name);
      EXPECT_EQ((*entry)["files"][i]["sha256"], want.files[i].sha256);
      EXPECT_EQ((*entry)["files"][i]["size"], want.files[i].size);
    }
  }
  EXPECT_NE(first, id);

  // The shapes it read from the fetched safetensors header, every chunk's CRC-32C right.
  EXPECT_TRUE(got["fetch"]["shapes"].get<bool>()) << got["fetch"].dump();
  EXPECT_EQ(got["fetch"]["crc_errors"], 0);
  EXPECT_EQ(
      got["config"],
      nlohmann::json({{"h", cfg.h}, {"A", cfg.A}, {"n_img", cfg.n_img}, {"F", cfg.F}, {"S", cfg.S}, {"T", cfg.T}}));

  // Its window, encoded here by the model in eval mode as PROTOCOL.md says the server does.
  std::vector<float> actions = floats(got["window"]["actions"]), img = floats(got["window"]["img"]),
                     state = floats(got["window"]["state"]), lang = floats(got["window"]["lang"]);
  ASSERT_EQ(actions.size(), size_t(cfg.h) * cfg.A);
  ASSERT_EQ(img.size(), size_t(cfg.n_img) * cfg.F);
  ASSERT_EQ(state.size(), size_t(cfg.S));
  if (lang.empty()) lang.assign(cfg.T, 0.0f);  // not task-aware: the server uses zeros
  auto model = trainer::load_model(root + "/ckpt/" + id + "/model.safetensors");
  ASSERT_TRUE(model.ok()) << model.status().to_string();
  trainer::Inputs<float> in;
  in.B = 1;
  in.actions = actions.data();
  in.img = img.data();
  in.state = state.data();
  in.lang = lang.data();
  std::vector<float> mean(cfg.dz), logvar(cfg.dz);
  model.value()->ata_encode(in, mean.data(), logvar.data());

  const nlohmann::json& enc = got["encode"];
  ASSERT_EQ(enc["code"], 0) << enc.dump();
  EXPECT_EQ(enc["batch"], 1);
  EXPECT_EQ(enc["dz"], cfg.dz);
  std::vector<float> got_mean = floats(enc["mean"]), got_logvar = floats(enc["logvar"]);
  ASSERT_EQ(got_mean.size(), size_t(cfg.dz));
  ASSERT_EQ(got_logvar.size(), size_t(cfg.dz));
  for (int i = 0; i < cfg.dz; ++i) {
    EXPECT_NEAR(got_mean[i], mean[i], 1e-6f * (1 + std::abs(mean[i]))) << i;
    EXPECT_NEAR(got_logvar[i], logvar[i], 1e-6f * (1 + std::abs(logvar[i]))) << i;
  }

  // The malformed request (one action float short): the documented code and message.
  const nlohmann::json& bad = got["malformed"];
  EXPECT_EQ(bad["code"], 1) << bad.dump();  // ERR_BAD_REQUEST
  size_t n_act = size_t(cfg.h) * cfg.A;
  EXPECT_EQ(bad["message"], "actions has " + std::to_string(n_act - 1) + " floats, expected " + std::to_string(n_act) +
                                " (batch x h x A)");
  EXPECT_TRUE(bad["mean"].empty());
  EXPECT_EQ(got["encode_replies"], 2) << "replies filtered to its own client id: exactly its two";

  EXPECT_EQ(server.stop(), 0) << server.log();
  EXPECT_EQ(server.log().find("WARNING"), std::string::npos) << server.log();
}

}  // namespace
}  // namespace rold::server
