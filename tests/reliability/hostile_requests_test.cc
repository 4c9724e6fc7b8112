// The hostile-input corpus, server part (issue 17 item 6; the file-input part is
// hostile_test.py): one table of bad requests to `rold serve`'s service, one test each, each
// asserting the exact error code and message of server/PROTOCOL.md, that the served
// checkpoints are byte for byte as before, and that a good request is still answered.
#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <string>

#include <gtest/gtest.h>

#include "rold/server/client.h"
#include "server/server_testing.h"

namespace rold::server {
namespace {

using namespace testing;  // NOLINT: the server fixtures

// What a case sends: its reply's (code, message).
struct Sent {
  int32_t code = -1;
  std::string message;
};

// A request's error as (code, message): reply_status puts the name first, "<NAME>: message".
Sent from_status(const Status& st) {
  for (int32_t c = 1; c <= 9; ++c) {
    const std::string name = std::string(error_name(c)) + ": ";
    if (st.message().rfind(name, 0) == 0) return {c, st.message().substr(name.size())};
  }
  return {-1, st.to_string()};
}

struct Served {
  std::string ata, lpg;  // checkpoint ids
  trainer::ModelConfig ata_cfg, lpg_cfg;
  Client* client = nullptr;
};

EncodeInput good_encode(const trainer::ModelConfig& cfg) {
  EncodeInput in;
  in.batch = 2;
  in.actions.assign(size_t(2) * cfg.h * cfg.A, 0.25f);
  in.img.assign(size_t(2) * cfg.n_img * cfg.F, 0.5f);
  return in;
}

ActInput good_act(const trainer::ModelConfig& cfg) {
  ActInput a;
  a.steps = 5;
  a.img.assign(size_t(cfg.n_img) * cfg.F, 0.5f);
  a.lang.assign(cfg.T, 0.f);
  return a;
}

Sent encode(Served& s, const std::string& id, const std::function<void(EncodeInput&)>& change) {
  EncodeInput in = good_encode(s.ata_cfg);
  change(in);
  auto r = s.client->encode(id, in);
  return r.ok() ? Sent{0, ""} : from_status(r.status());
}

Sent act(Served& s, const std::string& id, const std::function<void(ActInput&)>& change) {
  ActInput a = good_act(s.lpg_cfg);
  change(a);
  auto r = s.client->act(id, a);
  return r.ok() ? Sent{0, ""} : from_status(r.status());
}

Sent fetch(Served& s, const std::string& id, const std::string& file, uint32_t first, uint32_t n) {
  auto r = s.client->raw_fetch(id, file, first, n);
  if (!r.ok()) return {-1, r.status().to_string()};
  return {r.value().first, r.value().second};
}

struct Case {
  const char* name;
  int32_t code;
  std::string message;  // exact; {ata} stands for the ATA checkpoint's id
  std::function<Sent(Served&)> send;
};

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();

const std::vector<Case>& cases() {
  static const std::vector<Case> table = {
      {"FetchUnknownCheckpoint", rold_dds_ERR_UNKNOWN_CHECKPOINT, "unknown checkpoint 'no/such'",
       [](Served& s) { return fetch(s, "no/such", "model.safetensors", 0, 1); }},
      {"FetchPathTraversal", rold_dds_ERR_UNKNOWN_FILE, "checkpoint '{ata}' has no file '../../etc/passwd'",
       [](Served& s) { return fetch(s, s.ata, "../../etc/passwd", 0, 1); }},
      {"FetchZeroChunks", rold_dds_ERR_OVERSIZE, "max_chunks must be 1.." + std::to_string(rold_dds_MAX_CHUNKS_PER_REQUEST),
       [](Served& s) { return fetch(s, s.ata, "model.safetensors", 0, 0); }},
      {"FetchTooManyChunks", rold_dds_ERR_OVERSIZE, "max_chunks must be 1.." + std::to_string(rold_dds_MAX_CHUNKS_PER_REQUEST),
       [](Served& s) { return fetch(s, s.ata, "model.safetensors", 0, 100000); }},
      {"FetchPastTheEnd", rold_dds_ERR_BAD_REQUEST, "first_chunk 1073741824 >= chunk_count {chunks}",
       [](Served& s) { return fetch(s, s.ata, "model.safetensors", 1u << 30, 1); }},
      {"FetchEmptyId", rold_dds_ERR_BAD_REQUEST, "checkpoint_id and file must be 1..256 characters",
       [](Served& s) { return fetch(s, "", "model.safetensors", 0, 1); }},
      {"FetchIdOf5000Characters", rold_dds_ERR_BAD_REQUEST, "checkpoint_id and file must be 1..256 characters",
       [](Served& s) { return fetch(s, std::string(5000, 'x'), "model.safetensors", 0, 1); }},
      {"EncodeBatchZero", rold_dds_ERR_OVERSIZE, "batch must be 1..1024, got 0",
       [](Served& s) { return encode(s, s.ata, [](EncodeInput& in) { in.batch = 0; }); }},
      {"EncodeBatch5000", rold_dds_ERR_OVERSIZE, "batch must be 1..1024, got 5000",
       [](Served& s) { return encode(s, s.ata, [](EncodeInput& in) { in.batch = 5000; }); }},
      {"EncodeActionsOneShort", rold_dds_ERR_BAD_REQUEST, "actions has 55 floats, expected 56 (batch x h x A)",
       [](Served& s) { return encode(s, s.ata, [](EncodeInput& in) { in.actions.pop_back(); }); }},
      {"EncodeBatchThatLies", rold_dds_ERR_BAD_REQUEST, "actions has 56 floats, expected 84 (batch x h x A)",
       [](Served& s) { return encode(s, s.ata, [](EncodeInput& in) { in.batch = 3; }); }},
      {"EncodeNoImage", rold_dds_ERR_BAD_REQUEST, "img has 0 floats, expected 32 (batch x n_img x F)",
       [](Served& s) { return encode(s, s.ata, [](EncodeInput& in) { in.img.clear(); }); }},
      {"EncodeNaNAction", rold_dds_ERR_NOT_FINITE, "NaN or Inf in an input tensor",
       [](Served& s) { return encode(s, s.ata, [](EncodeInput& in) { in.actions[7] = kNaN; }); }},
      {"EncodeInfImage", rold_dds_ERR_NOT_FINITE, "NaN or Inf in an input tensor",
       [](Served& s) { return encode(s, s.ata, [](EncodeInput& in) { in.img[3] = kInf; }); }},
      {"EncodeUnknownCheckpoint", rold_dds_ERR_UNKNOWN_CHECKPOINT, "unknown checkpoint 'missing'",
       [](Served& s) { return encode(s, "missing", [](EncodeInput&) {}); }},
      {"ActImageOneShort", rold_dds_ERR_BAD_REQUEST, "img has 15 floats, expected 16 (n_img x F)",
       [](Served& s) { return act(s, s.lpg, [](ActInput& a) { a.img.pop_back(); }); }},
      {"ActLangOneLong", rold_dds_ERR_BAD_REQUEST, "lang has 9 floats, expected 8 (T)",
       [](Served& s) { return act(s, s.lpg, [](ActInput& a) { a.lang.push_back(0); }); }},
      {"ActNaNImage", rold_dds_ERR_NOT_FINITE, "NaN or Inf in an input tensor",
       [](Served& s) { return act(s, s.lpg, [](ActInput& a) { a.img[2] = kNaN; }); }},
      {"ActUnknownSampler", rold_dds_ERR_BAD_REQUEST, "sampler must be ddpm, ddim, ode or dpm2m, got 'euler'",
       [](Served& s) { return act(s, s.lpg, [](ActInput& a) { a.sampler = "euler"; }); }},
      {"ActZeroSteps", rold_dds_ERR_BAD_REQUEST, "ddim steps must be 1..1000, got 0",
       [](Served& s) { return act(s, s.lpg, [](ActInput& a) { a.steps = 0; }); }},
      {"ActOfAnAutoencoder", rold_dds_ERR_UNIMPLEMENTED, "an 'ata' checkpoint is not a policy (act, lisa, lpg, lpg_regress or dp)",
       [](Served& s) { return act(s, s.ata, [](ActInput&) {}); }},
  };
  return table;
}

class HostileRequest : public ::testing::TestWithParam<size_t> {};

std::string replaced(std::string s, const std::map<std::string, std::string>& values) {
  for (const auto& [k, v] : values)
    for (size_t at; (at = s.find(k)) != std::string::npos;) s.replace(at, k.size(), v);
  return s;
}

TEST_P(HostileRequest, GetsItsDocumentedErrorAndDamagesNothing) {
  const Case& c = cases()[GetParam()];
  const std::string root = temp_dir(std::string("hostile-") + c.name);
  Served s;
  s.ata_cfg = tiny_config(trainer::ModelKind::kAta);
  s.lpg_cfg = tiny_config(trainer::ModelKind::kLpg);
  s.ata = make_checkpoint(root, "ata", 1, 3, s.ata_cfg);
  s.lpg = make_checkpoint(root, "lpg", 1, 4, s.lpg_cfg);
  std::map<std::string, std::string> before;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file()) before[e.path().string()] = shards::read_file(e.path().string()).value();
  const uint64_t model_bytes = fs::file_size(root + "/" + s.ata + "/model.safetensors");
  DdsOptions dds = test_dds(std::string("hostile-") + c.name);
  ServerThread server(server_options(root, dds));
  auto client = connect_client(dds, "hostile");
  ASSERT_TRUE(client);
  s.client = client.get();

  const Sent got = c.send(s);
  const std::string want = replaced(
      c.message, {{"{ata}", s.ata}, {"{chunks}", std::to_string((model_bytes + kChunkBytes - 1) / kChunkBytes)}});
  EXPECT_EQ(got.code, c.code) << got.message;
  EXPECT_EQ(got.message, want);

  // Nothing served was damaged, and the service still answers a good request.
  std::map<std::string, std::string> after;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file()) after[e.path().string()] = shards::read_file(e.path().string()).value();
  EXPECT_TRUE(before == after) << "the served root changed";
  EXPECT_TRUE(client->encode(s.ata, good_encode(s.ata_cfg)).ok());
  std::printf("%s: %s: %s\n", c.name, error_name(got.code), got.message.c_str());
}

INSTANTIATE_TEST_SUITE_P(Corpus, HostileRequest, ::testing::Range<size_t>(0, cases().size()),
                         [](const ::testing::TestParamInfo<size_t>& i) { return std::string(cases()[i.param].name); });

}  // namespace
}  // namespace rold::server
