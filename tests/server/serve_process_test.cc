// `rold serve` as a real process: catalog over loopback to this process, SIGTERM -> the
// catalog instances are disposed and the process exits 0; `rold query` against it; a second
// server on the same domain and partition refuses to start.
#include "server/server_testing.h"

namespace rold::server {
namespace {

using namespace testing;

TEST(ServeProcess, SigtermDisposesAndExitsZero) {
  ASSERT_FALSE(rold_binary().empty()) << "ROLD_BINARY not set";
  std::string root = temp_dir("proc");
  std::string id = make_checkpoint(root, "run", 77, 9);
  ASSERT_TRUE(shards::write_file_atomic(root + "/status.json", R"({"step": 77, "loss": 1.5, "phase": "ata"})").ok());
  DdsOptions dds = test_dds("proc");
  ServeProcess server(dds, {"--checkpoints", root, "--status", root + "/status.json"}, root + "/serve.log");
  ASSERT_GT(server.pid(), 0);
  {
    auto client = connect_client(dds, "proc-client");
    ASSERT_TRUE(client);
    auto list = client->checkpoints();
    ASSERT_TRUE(list.ok());
    ASSERT_EQ(list.value().size(), 1u);
    EXPECT_EQ(list.value()[0].id, id);
    EXPECT_EQ(list.value()[0].step, 77);

    // The CLI clients against the same server.
    std::string dom = std::to_string(dds.domain_id);
    std::string qout = root + "/query.txt";
    EXPECT_EQ(
        run_to_end({rold_binary(), "query", "checkpoints", "--domain", dom, "--partition", dds.partition}, qout, 20000),
        0);
    EXPECT_NE(shards::read_file(qout).value().find(id), std::string::npos);
    EXPECT_EQ(run_to_end({rold_binary(), "query", "fetch", id, "--all", "--out", root + "-got", "--domain", dom,
                          "--partition", dds.partition},
                         qout, 20000),
              0)
        << shards::read_file(qout).value();
    EXPECT_EQ(shards::read_file(root + "-got/model.safetensors").value(),
              shards::read_file(root + "/" + id + "/model.safetensors").value());
    EXPECT_EQ(
        run_to_end({rold_binary(), "query", "status", "--domain", dom, "--partition", dds.partition}, qout, 20000), 0);
    EXPECT_NE(shards::read_file(qout).value().find("step 77"), std::string::npos);
    EXPECT_EQ(run_to_end({rold_binary(), "query", "fetch", "no/such", "--domain", dom, "--partition", dds.partition},
                         qout, 20000),
              3)
        << "unknown checkpoint is a not_found (exit 3)";

    EXPECT_EQ(server.stop(), 0) << server.log();
    // The disposes reached us: the catalog is empty after the orderly shutdown.
    auto after = client->checkpoints(200);
    ASSERT_TRUE(after.ok());
    EXPECT_TRUE(after.value().empty()) << "catalog instance not disposed";
  }
  std::string text = server.log();
  EXPECT_NE(text.find("exit after SIGTERM"), std::string::npos) << text;
}

TEST(ServeProcess, BadInvocationsFail) {
  ASSERT_FALSE(rold_binary().empty());
  std::string root = temp_dir("procbad");
  std::string out = root + "/out.txt";
  EXPECT_EQ(run_to_end({rold_binary(), "serve"}, out, 10000), 1);
  EXPECT_EQ(run_to_end({rold_binary(), "serve", "--checkpoints", root + "/missing"}, out, 10000), 3);
  ASSERT_TRUE(shards::write_file_atomic(root + "/bad.yaml", "workers: 2\nbogus: 1\n").ok());
  EXPECT_EQ(run_to_end({rold_binary(), "serve", "--checkpoints", root, "--config", root + "/bad.yaml"}, out, 10000), 1);
  EXPECT_NE(shards::read_file(out).value().find("unknown key 'bogus'"), std::string::npos);
}

TEST(ServeProcess, SecondServerOnTheSamePartitionRefusesToStart) {
  ASSERT_FALSE(rold_binary().empty());
  std::string root = temp_dir("rival");
  make_checkpoint(root, "run", 1, 1);
  DdsOptions dds = test_dds("rival");
  std::string domain = std::to_string(dds.domain_id);
  ServeProcess first({"--checkpoints", root, "--domain", domain, "--partition", dds.partition}, root + "/first.log");
  ASSERT_TRUE(first.wait_for_log("serving")) << first.log();

  ServeProcess second({"--checkpoints", root, "--domain", domain, "--partition", dds.partition}, root + "/second.log");
  EXPECT_EQ(second.exit_code(15000), 3) << second.log();
  std::string text = second.log();
  EXPECT_NE(text.find("another rold server (participant "), std::string::npos) << text;
  EXPECT_NE(text.find(") already serves domain " + domain + ", partition '" + dds.partition + "'"), std::string::npos)
      << text;
  EXPECT_EQ(text.find("serving"), std::string::npos) << "it must not have started: " << text;

  // Another partition of the same domain is another service: both run, neither warns.
  ServeProcess other({"--checkpoints", root, "--domain", domain, "--partition", dds.partition + "-other"},
                     root + "/other.log");
  ASSERT_TRUE(other.wait_for_log("serving")) << other.log();
  auto client = connect_client(dds, "rival-client");
  ASSERT_TRUE(client);
  EXPECT_EQ(client->checkpoints().value().size(), 1u);
  EXPECT_EQ(other.stop(), 0) << other.log();
  EXPECT_EQ(first.stop(), 0) << first.log();
  for (const std::string& log : {first.log(), other.log()}) EXPECT_EQ(log.find("WARNING"), std::string::npos) << log;
}

}  // namespace
}  // namespace rold::server
