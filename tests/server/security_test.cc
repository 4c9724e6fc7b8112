// DDS Security: `rold security init` material; a secured `rold serve` process is reachable
// by a client with a CA-signed identity, and invisible to a participant without credentials
// or with an identity from another CA (it can neither read the catalog nor get a request in).
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <cstdlib>

#include "rold/server/security.h"
#include "server/server_testing.h"

extern char** environ;

namespace rold::server {
namespace {

using namespace testing;

TEST(Security, InitWritesSignedDocuments) {
  std::string dir = temp_dir("secinit");
  fs::remove_all(dir);
  ASSERT_TRUE(security_init(dir).ok());
  for (const char* f : {"ca.pem", "ca.key", "server.pem", "server.key", "client1.pem", "client1.key",
                        "client2.pem", "governance.xml", "governance.p7s", "permissions.xml", "permissions.p7s"})
    EXPECT_TRUE(fs::exists(dir + "/" + f)) << f;
  std::string p7s = shards::read_file(dir + "/permissions.p7s").value();
  EXPECT_NE(p7s.find("application/x-pkcs7-signature"), std::string::npos);
  EXPECT_NE(p7s.find("CN=client1"), std::string::npos);
  EXPECT_EQ(security_init(dir).code(), StatusCode::kAlreadyExists) << "never overwrites keys";
  SecurityInitOptions bad;
  bad.clients = {"Bad Name"};
  EXPECT_EQ(security_init(temp_dir("secbad") + "/x", bad).code(), StatusCode::kInvalidArgument);
}

TEST(Security, OnlyCredentialedParticipantsSeeTheService) {
  const char* bin = std::getenv("ROLD_BINARY");
  ASSERT_TRUE(bin);
  std::string sec = temp_dir("sec") + "/sec";
  ASSERT_TRUE(security_init(sec).ok());
  std::string other = temp_dir("sec-other") + "/sec";  // a different CA
  ASSERT_TRUE(security_init(other).ok());
  std::string root = temp_dir("sec-ckpt");
  std::string id = make_checkpoint(root, "run", 5, 1);
  DdsOptions dds = test_dds("sec");
  std::vector<std::string> argv = {bin, "serve", "--checkpoints", root, "--security", sec, "--domain",
                                   std::to_string(dds.domain_id), "--partition", dds.partition};
  std::vector<char*> args;
  for (auto& a : argv) args.push_back(a.data());
  args.push_back(nullptr);
  std::string log = root + "/serve.log";
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 2, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  pid_t pid = -1;
  ASSERT_EQ(posix_spawn(&pid, bin, &fa, nullptr, args.data(), environ), 0);
  posix_spawn_file_actions_destroy(&fa);

  {
    // With valid credentials: catalog and a fetch work (encrypted, access-controlled).
    DdsOptions good = dds;
    good.security_dir = sec;
    good.identity = "client1";
    auto client = connect_client(good, "sec-client", 20000);
    ASSERT_TRUE(client) << shards::read_file(log).value();
    auto list = client->checkpoints();
    ASSERT_TRUE(list.ok());
    ASSERT_EQ(list.value().size(), 1u);
    std::string out = root + "/fetched.safetensors";
    ASSERT_TRUE(client->fetch(id, "model.safetensors", out).ok());
    EXPECT_EQ(shards::read_file(out).value(), shards::read_file(root + "/" + id + "/model.safetensors").value());
  }
  {
    // No credentials: never matches the server, so no catalog and no request gets through.
    ClientOptions co;
    co.dds = dds;
    co.client_id = "intruder";
    co.timeout_ms = 3000;
    auto intruder = Client::connect(co);
    EXPECT_FALSE(intruder.ok()) << "an unauthenticated participant matched the secured server";
    if (!intruder.ok()) {
      EXPECT_EQ(intruder.status().code(), StatusCode::kNotFound);
    }
  }
  {
    // Raw participant, no credentials: reads nothing from the catalog and its fetch request
    // gets no reply.
    auto p = create_participant(dds);
    ASSERT_TRUE(p.ok());
    dds_qos_t* pq = partition_qos(dds.partition);
    dds_entity_t sub = dds_create_subscriber(p.value(), pq, nullptr);
    dds_entity_t pub = dds_create_publisher(p.value(), pq, nullptr);
    dds_delete_qos(pq);
    dds_entity_t t = create_topic(p.value(), &rold_dds_CheckpointInfo_desc, kCatalogTopic).value();
    dds_qos_t* q = catalog_qos();
    dds_entity_t r = dds_create_reader(sub, t, q, nullptr);
    dds_delete_qos(q);
    dds_entity_t tr = create_topic(p.value(), &rold_dds_FetchRequest_desc, kFetchRequestTopic).value();
    dds_entity_t tc = create_topic(p.value(), &rold_dds_FetchChunk_desc, kFetchChunkTopic).value();
    q = request_qos();
    dds_entity_t w = dds_create_writer(pub, tr, q, nullptr);
    dds_entity_t rc = dds_create_reader(sub, tc, q, nullptr);
    dds_delete_qos(q);
    rold_dds_FetchRequest req{};
    req.client_id = const_cast<char*>("raw-intruder");
    req.request_id = 1;
    req.checkpoint_id = const_cast<char*>(id.c_str());
    req.file = const_cast<char*>("model.safetensors");
    req.max_chunks = 1;
    std::this_thread::sleep_for(std::chrono::milliseconds(2000));
    EXPECT_EQ(dds_write(w, &req), DDS_RETCODE_OK);
    std::this_thread::sleep_for(std::chrono::milliseconds(1000));
    void* samples[1] = {nullptr};
    dds_sample_info_t info;
    EXPECT_EQ(dds_take(r, samples, &info, 1, 1), 0) << "catalog readable without credentials";
    EXPECT_EQ(dds_take(rc, samples, &info, 1, 1), 0) << "a request without credentials was answered";
    dds_publication_matched_status_t pm;
    dds_get_publication_matched_status(w, &pm);
    EXPECT_EQ(pm.total_count, 0u);
    dds_delete(p.value());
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
  kill(pid, SIGTERM);
  int st = 0;
  waitpid(pid, &st, 0);
  EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << shards::read_file(log).value();
}

}  // namespace
}  // namespace rold::server
