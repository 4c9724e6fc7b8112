// DDS Security: `rold security init` material; a secured `rold serve` process is reachable
// by a client with a CA-signed identity and not by one whose identity another CA signed.
// Not here yet: a participant with no credentials at all. Cyclone 0.10 refuses to create an
// unsecured participant in a domain where this process already has a secured one, and a
// first attempt (unsecured participants first) crashed in Cyclone's gc thread; that check
// needs a separate process.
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
  ServeProcess server({"--checkpoints", root, "--security", sec, "--domain", std::to_string(dds.domain_id),
                       "--partition", dds.partition},
                      root + "/serve.log");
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

}  // namespace
}  // namespace rold::server
