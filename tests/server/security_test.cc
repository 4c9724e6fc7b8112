// DDS Security: `rold security init` material and its grants (a partition per identity); a
// secured `rold serve` process is reachable by a client with a CA-signed identity, not by one
// whose identity another CA signed, a revoked or an expired one, and not by a participant
// without credentials; one client sees none of another's replies and cannot use its id. That one runs in a process of its own (the independent
// participant): Cyclone 0.10 refuses an unsecured participant in a domain where the process
// already has a secured one, and an in-process attempt (unsecured participants first) crashed
// in Cyclone's gc thread.
#include "rold/server/security.h"
#include "rold/shards/clock.h"
#include "server/server_testing.h"

#include <ctime>

namespace rold::server {
namespace {

using namespace testing;

// A secured test's own domain. Cyclone 0.10 keeps its security state per domain and process:
// a second secured participant in a domain this process already used is refused readers its
// own permissions grant ("Not Allowed By Security"; seen for client2 after client1 of the
// same directory, and for client1 of another directory), so each test has its own domain and
// a second identity runs in a process of its own. Domain ids of other test processes may
// coincide: the partitions stay per process.
DdsOptions secured_dds(const std::string& tag, uint32_t k) {
  DdsOptions o = test_dds(tag);
  o.domain_id = 100 + static_cast<uint32_t>((getpid() + 17 * k) % 120);
  return o;
}

SecurityInitOptions for_partition(const DdsOptions& dds, std::vector<std::string> clients = {"client1", "client2"}) {
  SecurityInitOptions o;
  o.partition = dds.partition;
  o.clients = std::move(clients);
  return o;
}

DdsOptions as_identity(DdsOptions dds, const std::string& sec, const std::string& identity) {
  dds.security_dir = sec;
  dds.identity = identity;
  return dds;
}

// A secured test's material: the security directory (for its own domain and partition,
// client1 and client2 unless told), one ATA checkpoint (`id`) under `root`; serve() starts
// `rold serve --security` on them and waits until it serves.
struct Secured {
  DdsOptions dds;
  std::string sec, root, id;
  std::unique_ptr<ServeProcess> server;
  Secured(const std::string& tag, uint32_t k, std::vector<std::string> clients = {"client1", "client2"})
      : dds(secured_dds(tag, k)), sec(temp_dir(tag) + "/sec"), root(temp_dir(tag + "-ckpt")) {
    Status st = security_init(sec, for_partition(dds, std::move(clients)));
    EXPECT_TRUE(st.ok()) << st.to_string();
    id = make_checkpoint(root, "run", 5, 1);
  }
  ::testing::AssertionResult serve() {
    server = std::make_unique<ServeProcess>(dds, std::vector<std::string>{"--checkpoints", root, "--security", sec},
                                            root + "/serve.log");
    if (server->wait_for_log("serving")) return ::testing::AssertionSuccess();
    return ::testing::AssertionFailure() << server->log();
  }
};

// A file's text, "" when it cannot be read (for failure messages).
std::string text_of(const std::string& path) {
  auto t = shards::read_file(path);
  return t.ok() ? t.value() : "";
}

// The <grant> of one identity in permissions.xml.
std::string grant_of(const std::string& permissions, const std::string& name) {
  size_t at = permissions.find("<grant name=\"" + name + "\">");
  if (at == std::string::npos) return "";
  return permissions.substr(at, permissions.find("</grant>", at) - at);
}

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

TEST(Security, InitGrantsEachClientItsOwnPartitionOnly) {
  std::string dir = temp_dir("secgrants") + "/sec";
  SecurityInitOptions o;
  o.partition = "lab";
  o.clients = {"alice", "bob"};
  o.days = 2;
  ASSERT_TRUE(security_init(dir, o).ok());
  std::string xml = shards::read_file(dir + "/permissions.xml").value();
  EXPECT_EQ(xml.find("<partition>*</partition>"), std::string::npos) << xml;
  std::string alice = grant_of(xml, "alice"), server = grant_of(xml, "server");
  ASSERT_FALSE(alice.empty()) << xml;
  // Requests written and replies read in lab.id.alice only, the catalog and status read in lab.
  EXPECT_NE(alice.find("<publish><topics><topic>rold_fetch_request</topic><topic>rold_encode_request</topic>"
                       "<topic>rold_latents_request</topic><topic>rold_act_request</topic></topics><partitions>"
                       "<partition>lab.id.alice</partition></partitions></publish>"),
            std::string::npos)
      << alice;
  EXPECT_NE(alice.find("<subscribe><topics><topic>rold_fetch_chunk</topic><topic>rold_encode_reply</topic>"
                       "<topic>rold_latents_batch</topic><topic>rold_act_reply</topic></topics><partitions>"
                       "<partition>lab.id.alice</partition></partitions></subscribe>"),
            std::string::npos)
      << alice;
  EXPECT_NE(alice.find("<subscribe><topics><topic>rold_catalog</topic><topic>rold_training_status</topic></topics>"
                       "<partitions><partition>lab</partition></partitions></subscribe>"),
            std::string::npos)
      << alice;
  EXPECT_EQ(alice.find("lab.id.bob"), std::string::npos) << alice;
  EXPECT_EQ(alice.find("<publish><topics><topic>rold_catalog"), std::string::npos) << alice;
  EXPECT_NE(server.find("<partition>lab.id.*</partition>"), std::string::npos) << server;
  // The grant's validity window is --days from now; the certificate's too.
  EXPECT_NE(alice.find("<not_after>" + shards::utc_iso8601(std::time(nullptr) + 2 * 86400).substr(0, 10)),
            std::string::npos)
      << alice;
  SecurityInitOptions wild = o;
  wild.partition = "lab*";
  EXPECT_EQ(security_init(temp_dir("secwild") + "/x", wild).code(), StatusCode::kInvalidArgument);
}

TEST(Security, CaSignedClientIsServedForeignCaIsRefused) {
  ASSERT_FALSE(rold_binary().empty()) << "ROLD_BINARY not set";
  Secured s("sec", 1);
  std::string other = temp_dir("sec-other") + "/sec";  // a different CA
  ASSERT_TRUE(security_init(other, for_partition(s.dds)).ok());
  ASSERT_TRUE(s.serve());
  {
    // With valid credentials: catalog and a fetch work (encrypted, access-controlled).
    auto client = connect_client(as_identity(s.dds, s.sec, "client1"), "client1/sec-client", 20000);
    ASSERT_TRUE(client) << s.server->log();
    auto list = client->checkpoints();
    ASSERT_TRUE(list.ok());
    ASSERT_EQ(list.value().size(), 1u);
    std::string out = s.root + "/fetched.safetensors";
    ASSERT_TRUE(client->fetch(s.id, "model.safetensors", out).ok());
    EXPECT_EQ(shards::read_file(out).value(), shards::read_file(s.root + "/" + s.id + "/model.safetensors").value());
  }
  // An identity signed by another CA is refused too; in a process of its own (one security
  // directory per domain and process: secured_dds).
  nlohmann::json foreign = run_independent(
      s.dds, {"--security", other, "--identity", "client1", "--checkpoint", s.id, "--timeout-ms", "3000"},
      s.root + "/foreign.json");
  ASSERT_FALSE(foreign.is_null());
  EXPECT_FALSE(foreign["matched"].get<bool>()) << "a participant with a foreign CA's identity matched";
  EXPECT_TRUE(foreign["catalog"].empty()) << foreign.dump();
  EXPECT_EQ(foreign["encode_replies"], 0) << foreign.dump();
  EXPECT_EQ(s.server->stop(), 0) << s.server->log();
}

TEST(Security, ParticipantWithoutCredentialsCannotReadOrWrite) {
  ASSERT_FALSE(rold_binary().empty()) << "ROLD_BINARY not set";
  Secured s("sec-none", 2);
  ASSERT_TRUE(s.serve());

  // No credentials: it matches nothing, sees no catalog sample and its requests (for the
  // checkpoint's real id) get no reply, within 3 s of waiting for each.
  nlohmann::json none = run_independent(s.dds, {"--checkpoint", s.id, "--timeout-ms", "3000"}, s.root + "/none.json");
  ASSERT_FALSE(none.is_null());
  EXPECT_FALSE(none["matched"].get<bool>()) << none.dump();
  EXPECT_TRUE(none["catalog"].empty()) << none.dump();
  EXPECT_EQ(none["encode_replies"], 0) << none.dump();
  EXPECT_FALSE(none.contains("encode")) << none.dump();

  // The server is unharmed, and serves a client with credentials, the same program, right
  // after. Then it exits 0: a secured process that stops while a secured peer is fresh used to
  // crash in exit() (shutdown_dds).
  ASSERT_FALSE(s.server->exited()) << s.server->log();
  nlohmann::json good =
      run_independent(s.dds, {"--checkpoint", s.id, "--security", s.sec, "--identity", "client1"}, s.root + "/good.json");
  ASSERT_FALSE(good.is_null());
  EXPECT_TRUE(good["matched"].get<bool>()) << good.dump();
  ASSERT_EQ(good["catalog"].size(), 1u) << good.dump();
  EXPECT_EQ(good["catalog"][0]["id"], s.id);
  EXPECT_EQ(good["encode"]["code"], 0) << good.dump();
  EXPECT_EQ(good["malformed"]["code"], 1) << good.dump();
  EXPECT_EQ(s.server->stop(), 0) << s.server->log();
  std::string log = s.server->log();
  for (size_t at = 0, end; at < log.size(); at = end + 1) {
    end = log.find('\n', at);
    if (end == std::string::npos) end = log.size();
    EXPECT_EQ(log.compare(at, 12, "rold serve: "), 0) << "a line not from the server: " << log.substr(at, end - at);
    EXPECT_EQ(log.substr(at, end - at).find("WARNING"), std::string::npos) << log;
  }
}

// Two secured identities of one security directory (docs/server.md, "Security"): client B
// (client2, its own process) spies on client A's partition and on the served partition while
// A (client1, this process) fetches, encodes and acts; access control refuses those readers,
// and B's unfiltered readers in its own partition see its own replies and none of A's.
TEST(Security, ClientSeesNoneOfAnotherClientsReplies) {
  ASSERT_FALSE(rold_binary().empty()) << "ROLD_BINARY not set";
  Secured s("sec-iso", 3);
  const std::string& ata = s.id;
  auto lpg_cfg = tiny_config(trainer::ModelKind::kLpg);
  std::string lpg = make_checkpoint(s.root, "lpg", 1, 31, lpg_cfg);
  ASSERT_TRUE(s.serve());

  const std::string a_partition = identity_partition(s.dds.partition, "client1");
  const std::string b_partition = identity_partition(s.dds.partition, "client2");
  const std::string b_out = s.root + "/b.json", a_done = s.root + "/a-done";
  pid_t b = spawn({ROLD_INDEPENDENT_PARTICIPANT, std::to_string(s.dds.domain_id), s.dds.partition, "--security", s.sec,
                   "--identity", "client2", "--checkpoint", ata, "--timeout-ms", "10000", "--spy", a_partition,
                   "--spy", s.dds.partition, "--spy", b_partition, "--listen-ms", "60000", "--until", a_done},
                  b_out, b_out + ".stderr");
  ASSERT_GT(b, 0);
  bool listening = false;
  for (int i = 0; i < 1500 && !listening; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    auto err = shards::read_file(b_out + ".stderr");
    listening = err.ok() && err.value().find("listening") != std::string::npos;
  }
  ASSERT_TRUE(listening) << text_of(b_out + ".stderr") << s.server->log();

  // A works while B listens: a checkpoint file, an encode, an action chunk (EXPECT: B's
  // findings are checked even when A was not served).
  auto a = connect_client(as_identity(s.dds, s.sec, "client1"), "client1/a", 5000);
  ASSERT_TRUE(a) << s.server->log();
  EXPECT_EQ(a->id(), "client1/a");
  FetchOptions once;
  once.retries = 0;
  auto fetched = a->fetch(ata, "model.safetensors", s.root + "/a.safetensors", once);
  EXPECT_TRUE(fetched.ok() && fetched.value().complete) << fetched.status().to_string();
  EXPECT_TRUE(text_of(s.root + "/a.safetensors") == text_of(s.root + "/" + ata + "/model.safetensors"))
      << "A's fetched file differs from the served one";
  auto cfg = tiny_config();
  EncodeInput in;
  in.batch = 1;
  in.actions.assign(size_t(cfg.h) * cfg.A, 0.1f);
  in.img.assign(size_t(cfg.n_img) * cfg.F, 0.2f);
  auto e = a->encode(ata, in);
  EXPECT_TRUE(e.ok()) << e.status().to_string();
  ActInput act;
  act.img.assign(size_t(lpg_cfg.n_img) * lpg_cfg.F, 0.3f);
  act.steps = 5;
  auto chunk = a->act(lpg, act);
  EXPECT_TRUE(chunk.ok()) << chunk.status().to_string();
  // A's replies have all arrived at A; a moment more for any copy on its way to B, then B stops.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  ASSERT_TRUE(shards::write_file_atomic(a_done, "").ok());

  ASSERT_EQ(wait_exit(b, 70000), 0) << text_of(b_out + ".stderr");
  auto j = nlohmann::json::parse(shards::read_file(b_out).value(), nullptr, false);
  ASSERT_TRUE(j.is_object()) << text_of(b_out);
  // B itself is served, under its own identity.
  EXPECT_TRUE(j["matched"].get<bool>()) << j.dump();
  EXPECT_EQ(j["encode"]["code"], 0) << j.dump();
  ASSERT_EQ(j["spies"].size(), 3u) << j.dump();
  for (int k : {0, 1}) {  // A's partition, the served partition: refused by access control
    EXPECT_FALSE(j["spies"][k]["created"].get<bool>()) << j.dump();
    EXPECT_EQ(j["spies"][k]["samples"], 0) << j.dump();
  }
  // Its own partition: its own replies (the fetch and both encodes), none of A's.
  EXPECT_TRUE(j["spies"][2]["created"].get<bool>()) << j.dump();
  EXPECT_GE(j["spies"][2]["samples"].get<int>(), 3) << j.dump();
  EXPECT_EQ(j["spies"][2]["foreign"], 0) << j.dump();
  EXPECT_EQ(s.server->stop(), 0) << s.server->log();
}

// B sends requests in the name of A (client_id "client1/a", from identity client2): the server
// drops and counts them, A receives nothing, B nothing either; A is served as before.
TEST(Security, ClientCannotUseAnotherClientsId) {
  ASSERT_FALSE(rold_binary().empty()) << "ROLD_BINARY not set";
  Secured s("sec-forge", 4);
  ASSERT_TRUE(s.serve());
  auto a = connect_client(as_identity(s.dds, s.sec, "client1"), "client1/a", 20000);
  ASSERT_TRUE(a) << s.server->log();

  nlohmann::json forged = run_independent(s.dds,
                                          {"--security", s.sec, "--identity", "client2", "--client-id", "client1/a",
                                           "--checkpoint", s.id, "--timeout-ms", "3000"},
                                          s.root + "/forged.json");
  ASSERT_FALSE(forged.is_null());
  EXPECT_TRUE(forged["matched"].get<bool>()) << forged.dump();  // authenticated, its own partition
  EXPECT_EQ(forged["fetch"]["chunks"], 0) << forged.dump();
  EXPECT_EQ(forged["encode_replies"], 0) << forged.dump();
  // Nothing went to A either: the forged encodes (request ids 1 and 2) got no reply anywhere.
  auto to_a = a->collect_encode_replies(2, 1500);
  ASSERT_TRUE(to_a.ok());
  EXPECT_TRUE(to_a.value().empty()) << to_a.value().size() << " replies reached A";
  ASSERT_TRUE(s.server->wait_for_log("refused 1 request(s) so far whose client_id is not the sender's identity; "
                                  "last: 'client1/a' from identity 'client2'"))
      << s.server->log();
  // A is served; its budget was not spent by B.
  ASSERT_TRUE(a->fetch(s.id, "model.safetensors", s.root + "/a.safetensors").ok());
  EXPECT_EQ(s.server->stop(), 0) << s.server->log();
  // One fetch and two encodes, each counted.
  EXPECT_NE(s.server->log().find("WARNING: refused 3 request(s) whose client_id was not the sender's identity"),
            std::string::npos)
      << s.server->log();
}

// Re-signs identity `name` of dir with a validity window in the past (`openssl ca` with its
// own throwaway database; the same subject and key): a certificate that expired on 2020-01-02.
void make_expired(const std::string& dir, const std::string& name) {
  const std::string d = dir + "/";
  ASSERT_TRUE(shards::write_file_atomic(d + "expired.txt", "").ok());
  ASSERT_TRUE(shards::write_file_atomic(d + "expired-serial.txt", "4D\n").ok());
  ASSERT_TRUE(shards::write_file_atomic(d + "expired.cnf", "[ca]\ndefault_ca = x\n[x]\ndatabase = " + d +
                                                               "expired.txt\nserial = " + d +
                                                               "expired-serial.txt\nnew_certs_dir = " + dir +
                                                               "\ndefault_md = sha256\npolicy = p\n[p]\n"
                                                               "commonName = supplied\n")
                  .ok());
  ASSERT_EQ(run_to_end({"/usr/bin/openssl", "req", "-new", "-key", d + name + ".key", "-out", d + name + ".csr",
                        "-subj", "/C=NL/O=rold/CN=" + name},
                       d + "openssl.log", 20000),
            0);
  ASSERT_EQ(run_to_end({"/usr/bin/openssl", "ca", "-batch", "-config", d + "expired.cnf", "-cert", d + "ca.pem",
                        "-keyfile", d + "ca.key", "-in", d + name + ".csr", "-out", d + name + ".pem", "-startdate", "20200101000000Z", "-enddate", "20200102000000Z", "-notext",
                        "-preserveDN"},
                       d + "openssl.log", 20000),
            0)
      << text_of(d + "openssl.log");
}

// A revoked certificate (its holder keeps its old material, without the new CRL) and an
// expired one are refused; a valid identity of the same directory is served.
TEST(Security, RevokedOrExpiredCertificateIsRefused) {
  ASSERT_FALSE(rold_binary().empty()) << "ROLD_BINARY not set";
  Secured s("sec-revoke", 5, {"client1", "client2", "client3"});
  std::string old = temp_dir("sec-revoke-old") + "/sec";  // client2's copy, from before
  fs::copy(s.sec, old, fs::copy_options::recursive);
  ASSERT_TRUE(security_revoke(s.sec, "client2").ok());
  EXPECT_TRUE(fs::exists(s.sec + "/crl.pem"));
  EXPECT_EQ(security_revoke(s.sec, "nobody").code(), StatusCode::kNotFound);
  EXPECT_EQ(security_revoke(s.sec, "client2").code(), StatusCode::kAlreadyExists);
  std::string expired = temp_dir("sec-revoke-exp") + "/sec";  // client3 re-signed, expired
  fs::copy(s.sec, expired, fs::copy_options::recursive);
  fs::remove(expired + "/crl.pem");
  make_expired(expired, "client3");

  ASSERT_TRUE(s.serve());
  {
    auto good = connect_client(as_identity(s.dds, s.sec, "client1"), "client1/good", 20000);
    ASSERT_TRUE(good) << s.server->log();
    ASSERT_TRUE(good->fetch(s.id, "model.safetensors", s.root + "/good.safetensors").ok());
  }
  // Each in a process of its own (one secured identity per domain and process: see
  // secured_dds). The server refuses client2 in the handshake (its CRL); client2 itself
  // knows of none: it is authenticated by nobody, sees no catalog and gets no reply.
  nlohmann::json revoked = run_independent(
      s.dds, {"--security", old, "--identity", "client2", "--checkpoint", s.id, "--timeout-ms", "4000"},
      s.root + "/revoked.json");
  ASSERT_FALSE(revoked.is_null());
  EXPECT_FALSE(revoked["matched"].get<bool>()) << revoked.dump();
  EXPECT_TRUE(revoked["catalog"].empty()) << revoked.dump();
  EXPECT_EQ(revoked["encode_replies"], 0) << revoked.dump();
  // An expired certificate: Cyclone's authentication plugin refuses it already in the
  // participant that holds it (validate_local_identity), before any handshake: the
  // independent participant exits 2, "dds_create_participant: Not Allowed By Security".
  const std::string exp_out = s.root + "/expired.json";
  EXPECT_EQ(run_to_end({ROLD_INDEPENDENT_PARTICIPANT, std::to_string(s.dds.domain_id), s.dds.partition, "--security",
                        expired, "--identity", "client3", "--timeout-ms", "4000"},
                       exp_out, 30000, exp_out + ".stderr"),
            2);
  EXPECT_NE(text_of(exp_out + ".stderr").find("dds_create_participant"), std::string::npos)
      << text_of(exp_out + ".stderr");
  EXPECT_NE(text_of(exp_out + ".stderr").find("certificate has expired"), std::string::npos)
      << text_of(exp_out + ".stderr");
  // The same material with client3's valid certificate is served: only the dates differ.
  nlohmann::json valid = run_independent(
      s.dds, {"--security", s.sec, "--identity", "client3", "--checkpoint", s.id, "--timeout-ms", "10000"},
      s.root + "/valid.json");
  ASSERT_FALSE(valid.is_null());
  EXPECT_TRUE(valid["matched"].get<bool>()) << valid.dump();
  EXPECT_EQ(valid["encode"]["code"], 0) << valid.dump();
  EXPECT_EQ(s.server->stop(), 0) << s.server->log();
}

}  // namespace
}  // namespace rold::server
