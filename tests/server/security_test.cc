// DDS Security: `rold security init` material; a secured `rold serve` process is reachable
// by a client with a CA-signed identity, not by one whose identity another CA signed, and not
// by a participant without credentials. That one runs in a process of its own (the independent
// participant): Cyclone 0.10 refuses an unsecured participant in a domain where the process
// already has a secured one, and an in-process attempt (unsecured participants first) crashed
// in Cyclone's gc thread.
#include "rold/server/security.h"
#include "server/server_testing.h"

namespace rold::server {
namespace {

using namespace testing;

TEST(Security, InitWritesSignedDocuments) {
  std::string dir = temp_dir("secinit");
  fs::remove_all(dir);
  ASSERT_TRUE(security_init(dir).ok());
  for (const char* f : {"ca.pem", "ca.key", "server.pem", "server.key", "client1.pem", "client1.key", "client2.pem",
                        "governance.xml", "governance.p7s", "permissions.xml", "permissions.p7s"})
    EXPECT_TRUE(fs::exists(dir + "/" + f)) << f;
  std::string p7s = shards::read_file(dir + "/permissions.p7s").value();
  EXPECT_NE(p7s.find("application/x-pkcs7-signature"), std::string::npos);
  EXPECT_NE(p7s.find("CN=client1"), std::string::npos);
  EXPECT_EQ(security_init(dir).code(), StatusCode::kAlreadyExists) << "never overwrites keys";
  SecurityInitOptions bad;
  bad.clients = {"Bad Name"};
  EXPECT_EQ(security_init(temp_dir("secbad") + "/x", bad).code(), StatusCode::kInvalidArgument);
}

TEST(Security, CaSignedClientIsServedForeignCaIsRefused) {
  ASSERT_FALSE(rold_binary().empty()) << "ROLD_BINARY not set";
  std::string sec = temp_dir("sec") + "/sec";
  ASSERT_TRUE(security_init(sec).ok());
  std::string other = temp_dir("sec-other") + "/sec";  // a different CA
  ASSERT_TRUE(security_init(other).ok());
  std::string root = temp_dir("sec-ckpt");
  std::string id = make_checkpoint(root, "run", 5, 1);
  DdsOptions dds = test_dds("sec");
  ServeProcess server(dds, {"--checkpoints", root, "--security", sec}, root + "/serve.log");
  {
    // With valid credentials: catalog and a fetch work (encrypted, access-controlled).
    DdsOptions good = dds;
    good.security_dir = sec;
    good.identity = "client1";
    auto client = connect_client(good, "sec-client", 20000);
    ASSERT_TRUE(client) << server.log();
    auto list = client->checkpoints();
    ASSERT_TRUE(list.ok());
    ASSERT_EQ(list.value().size(), 1u);
    std::string out = root + "/fetched.safetensors";
    ASSERT_TRUE(client->fetch(id, "model.safetensors", out).ok());
    EXPECT_EQ(shards::read_file(out).value(), shards::read_file(root + "/" + id + "/model.safetensors").value());
  }
  {
    // An identity signed by another CA is refused too.
    DdsOptions foreign = dds;
    foreign.security_dir = other;
    foreign.identity = "client1";
    ClientOptions co;
    co.dds = foreign;
    co.client_id = "foreign";
    co.timeout_ms = 3000;
    auto c = Client::connect(co);
    EXPECT_FALSE(c.ok()) << "a participant with a foreign CA's identity matched";
  }
  EXPECT_EQ(server.stop(), 0) << server.log();
}

TEST(Security, ParticipantWithoutCredentialsCannotReadOrWrite) {
  ASSERT_FALSE(rold_binary().empty()) << "ROLD_BINARY not set";
  std::string sec = temp_dir("sec-none") + "/sec";
  ASSERT_TRUE(security_init(sec).ok());
  std::string root = temp_dir("sec-none-ckpt");
  std::string id = make_checkpoint(root, "run", 5, 1);
  DdsOptions dds = test_dds("sec-none");
  ServeProcess server(dds, {"--checkpoints", root, "--security", sec}, root + "/serve.log");
  ASSERT_TRUE(server.wait_for_log("serving")) << server.log();

  // No credentials: it matches nothing, sees no catalog sample and its requests (for the
  // checkpoint's real id) get no reply, within 3 s of waiting for each.
  nlohmann::json none = run_independent(dds, {"--checkpoint", id, "--timeout-ms", "3000"}, root + "/none.json");
  ASSERT_FALSE(none.is_null());
  EXPECT_FALSE(none["matched"].get<bool>()) << none.dump();
  EXPECT_TRUE(none["catalog"].empty()) << none.dump();
  EXPECT_EQ(none["encode_replies"], 0) << none.dump();
  EXPECT_FALSE(none.contains("encode")) << none.dump();

  // The server is unharmed, and serves a client with credentials, the same program, right
  // after. Then it exits 0: a secured process that stops while a secured peer is fresh used to
  // crash in exit() (shutdown_dds).
  ASSERT_FALSE(server.exited()) << server.log();
  nlohmann::json good =
      run_independent(dds, {"--checkpoint", id, "--security", sec, "--identity", "client1"}, root + "/good.json");
  ASSERT_FALSE(good.is_null());
  EXPECT_TRUE(good["matched"].get<bool>()) << good.dump();
  ASSERT_EQ(good["catalog"].size(), 1u) << good.dump();
  EXPECT_EQ(good["catalog"][0]["id"], id);
  EXPECT_EQ(good["encode"]["code"], 0) << good.dump();
  EXPECT_EQ(good["malformed"]["code"], 1) << good.dump();
  EXPECT_EQ(server.stop(), 0) << server.log();
  std::string log = server.log();
  for (size_t at = 0, end; at < log.size(); at = end + 1) {
    end = log.find('\n', at);
    if (end == std::string::npos) end = log.size();
    EXPECT_EQ(log.compare(at, 12, "rold serve: "), 0) << "a line not from the server: " << log.substr(at, end - at);
    EXPECT_EQ(log.substr(at, end - at).find("WARNING"), std::string::npos) << log;
  }
}

}  // namespace
}  // namespace rold::server
