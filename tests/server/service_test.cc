// The service and the client library over real DDS participants on loopback, in one process
// (each test on its own partition of a per-process domain).
#include "rold/server/service.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <thread>

#include "rold/server/catalog.h"
#include "rold/server/client.h"
#include "server/server_testing.h"

namespace rold::server {
namespace {

using namespace testing;

TEST(Catalog, ReadsKindStepLossAndHashes) {
  std::string root = temp_dir("catalog");
  std::string id = make_checkpoint(root, "run", 1200, 7);
  Catalog cat(root);
  std::vector<std::string> problems;
  auto changed = cat.scan(&problems);
  ASSERT_EQ(changed.size(), 1u);
  EXPECT_TRUE(problems.empty());
  const auto& m = changed[0];
  EXPECT_EQ(m.id, id);
  EXPECT_EQ(m.model_kind, trainer::ModelKind::kAta);
  EXPECT_EQ(m.preset, "tiny");
  EXPECT_EQ(m.step, 1200);
  EXPECT_DOUBLE_EQ(m.val_loss, 0.25);
  ASSERT_EQ(m.files.size(), 2u);
  EXPECT_EQ(m.files[0].name, "model.safetensors");
  EXPECT_EQ(m.files[0].sha256, sha256_file(root + "/" + id + "/model.safetensors").value());
  EXPECT_EQ(m.files[0].chunk_count, (m.files[0].size + kChunkBytes - 1) / kChunkBytes);
  EXPECT_EQ(m.size, m.files[0].size + m.files[1].size);
  EXPECT_TRUE(cat.scan(&problems).empty()) << "an unchanged checkpoint is not re-published";
  // A directory with only one of the two files is not a checkpoint.
  fs::create_directories(root + "/run/step-0000009");
  ASSERT_TRUE(shards::write_file_atomic(root + "/run/step-0000009/state.json", "{}").ok());
  EXPECT_TRUE(cat.scan(&problems).empty());
  EXPECT_EQ(cat.size(), 1u);
}

// Rewrites a file with one byte flipped in its middle, a second later by its mtime (the
// catalog looks at a checkpoint again when a file's size or mtime changes).
void damage(const std::string& path) {
  std::string bytes = shards::read_file(path).value();
  bytes[bytes.size() / 2] ^= 0x40;
  ASSERT_TRUE(shards::write_file_atomic(path, bytes).ok());
  fs::last_write_time(path, fs::last_write_time(path) + std::chrono::seconds(1));
}

TEST(Catalog, RejectsCheckpointsThatFailTheirChecksWithTheReason) {
  std::string root = temp_dir("rejected");
  std::string good = make_checkpoint(root, "run", 1, 7);
  std::string crc = make_checkpoint(root, "run", 2, 8);
  std::string header = make_checkpoint(root, "run", 3, 9);
  // One flipped byte in the weights: the CRC-32C in state.json no longer matches.
  damage(root + "/" + crc + "/model.safetensors");
  // A model file whose header is not JSON, its size and CRC-32C recorded.
  const std::string bad_header = std::string("\x10\0\0\0\0\0\0\0", 8) + "{not json}      ";
  ASSERT_TRUE(shards::write_file_atomic(root + "/" + header + "/model.safetensors", bad_header).ok());
  ASSERT_TRUE(trainer::write_checkpoint_state(root + "/" + header, {{"step", 3}}, {trainer::kModelFile}).ok());
  Catalog cat(root);
  std::vector<std::string> problems;
  auto found = cat.scan(&problems);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_EQ(found[0].id, good);
  EXPECT_EQ(cat.size(), 1u);
  EXPECT_FALSE(cat.find(crc)) << "a rejected checkpoint is not served";
  EXPECT_FALSE(cat.find(header));
  ASSERT_EQ(problems.size(), 2u);
  std::sort(problems.begin(), problems.end());
  EXPECT_EQ(problems[0].rfind(root + "/" + crc + "/model.safetensors: CRC-32C ", 0), 0u) << problems[0];
  EXPECT_NE(problems[0].find(", state.json says "), std::string::npos) << problems[0];
  EXPECT_EQ(problems[1], root + "/" + header +
                             "/model.safetensors: offset 8: InvalidHeaderDeserialization: header is not a JSON object");
  // Reported once: unchanged, it is not looked at again.
  problems.clear();
  EXPECT_TRUE(cat.scan(&problems).empty());
  EXPECT_TRUE(problems.empty()) << problems[0];
  // Written again, it is served.
  make_checkpoint(root, "run", 2, 8);
  for (const char* f : {"model.safetensors", "state.json"}) {
    const std::string p = root + "/" + crc + "/" + f;
    fs::last_write_time(p, fs::last_write_time(p) + std::chrono::seconds(2));
  }
  found = cat.scan(&problems);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_EQ(found[0].id, crc);
  EXPECT_TRUE(problems.empty()) << problems[0];
  // Damaged while served, it is served no more.
  damage(root + "/" + good + "/model.safetensors");
  EXPECT_TRUE(cat.scan(&problems).empty());
  ASSERT_EQ(problems.size(), 1u);
  EXPECT_EQ(problems[0].rfind(root + "/" + good + "/model.safetensors: CRC-32C ", 0), 0u) << problems[0];
  EXPECT_FALSE(cat.find(good));
  EXPECT_EQ(cat.size(), 1u);
}

TEST(Service, CatalogReachesLateJoinersAndGrows) {
  std::string root = temp_dir("late");
  std::string a = make_checkpoint(root, "pre", 100, 1);
  std::string b = make_checkpoint(root, "pre", 200, 2);
  DdsOptions dds = test_dds("late");
  ServerThread server(server_options(root, dds));
  // Join after the catalog was written: transient-local delivers it.
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  auto client = connect_client(dds, "late-joiner");
  ASSERT_TRUE(client);
  auto list = client->checkpoints();
  ASSERT_TRUE(list.ok()) << list.status().to_string();
  ASSERT_EQ(list.value().size(), 2u);
  EXPECT_EQ(list.value()[0].id, a);
  EXPECT_EQ(list.value()[1].id, b);
  EXPECT_EQ(list.value()[1].step, 200);
  EXPECT_EQ(list.value()[1].model_kind, trainer::ModelKind::kAta);
  EXPECT_EQ(list.value()[1].files.size(), 2u);
  EXPECT_EQ(list.value()[1].files[0].sha256, sha256_file(root + "/" + b + "/model.safetensors").value());
  // A checkpoint written while serving is picked up by the periodic rescan.
  std::string c = make_checkpoint(root, "ft", 50, 3);
  bool seen = false;
  for (int i = 0; i < 30 && !seen; ++i) {
    auto l = client->checkpoints(100);
    ASSERT_TRUE(l.ok());
    for (const auto& m : l.value()) seen |= m.id == c;
  }
  EXPECT_TRUE(seen) << c << " did not appear in the catalog";
  // A second late joiner sees all three.
  auto client2 = connect_client(dds, "late-joiner-2");
  ASSERT_TRUE(client2);
  EXPECT_EQ(client2->checkpoints().value().size(), 3u);
}

TEST(Service, FetchIsByteIdenticalAndResumes) {
  std::string root = temp_dir("fetch");
  auto cfg = tiny_config();
  cfg.d = 64;  // a few hundred KiB: several chunks
  std::string id = make_checkpoint(root, "run", 10, 5, cfg);
  std::string src = root + "/" + id + "/model.safetensors";
  DdsOptions dds = test_dds("fetch");
  ServerThread server(server_options(root, dds));
  auto client = connect_client(dds, "fetcher");
  ASSERT_TRUE(client);
  std::string out = temp_dir("fetch-out") + "/model.safetensors";
  uint64_t size = fs::file_size(src);
  uint32_t count = static_cast<uint32_t>((size + kChunkBytes - 1) / kChunkBytes);
  ASSERT_GT(count, 6u);

  FetchOptions interrupted;
  interrupted.window = 3;
  interrupted.stop_after_chunks = 5;
  auto r1 = client->fetch(id, "model.safetensors", out, interrupted);
  ASSERT_TRUE(r1.ok()) << r1.status().to_string();
  EXPECT_FALSE(r1.value().complete);
  EXPECT_EQ(r1.value().chunks_received, 5u);
  EXPECT_FALSE(fs::exists(out));
  EXPECT_EQ(fs::file_size(out + ".part"), 5ull * kChunkBytes);

  // The server answers whole requests: two requests of 3 chunks, of which the client kept 5.
  // Its counter may lag the client's receipt, so wait for those 6 before measuring the resume.
  for (int i = 0; i < 200 && server.service().counters().chunks_sent < 6; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  uint64_t sent_before = server.service().counters().chunks_sent;
  ASSERT_EQ(sent_before, 6u) << "the interrupted fetch asked for two windows of 3 chunks";
  auto t0 = std::chrono::steady_clock::now();
  auto r2 = client->fetch(id, "model.safetensors", out);
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(r2.ok()) << r2.status().to_string();
  EXPECT_TRUE(r2.value().complete);
  EXPECT_EQ(r2.value().resumed_from, 5u);
  EXPECT_EQ(r2.value().chunks_received, count - 5);
  for (int i = 0; i < 200 && server.service().counters().chunks_sent - sent_before < count - 5; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  std::this_thread::sleep_for(std::chrono::milliseconds(50));  // room for any re-sent chunk to show
  EXPECT_EQ(server.service().counters().chunks_sent - sent_before, count - 5)
      << "resume must not re-send chunks the client has";
  EXPECT_EQ(shards::read_file(out).value(), shards::read_file(src).value());
  std::printf("fetch: %u chunks, %.2f MB in %.3f s (%.1f MB/s, incl. catalog read)\n", count - 5,
              (count - 5) * double(kChunkBytes) / 1e6, secs, (count - 5) * double(kChunkBytes) / 1e6 / secs);

  // state.json too (a single short chunk).
  std::string out2 = fs::path(out).parent_path().string() + "/state.json";
  ASSERT_TRUE(client->fetch(id, "state.json", out2).ok());
  EXPECT_EQ(shards::read_file(out2).value(), shards::read_file(root + "/" + id + "/state.json").value());
}

EncodeInput encode_input(const trainer::ModelConfig& cfg, uint32_t B, uint64_t salt) {
  EncodeInput in;
  in.batch = B;
  in.actions.resize(size_t(B) * cfg.h * cfg.A);
  in.img.resize(size_t(B) * cfg.n_img * cfg.F);
  for (size_t i = 0; i < in.actions.size(); ++i) in.actions[i] = std::sin(0.37 * i + salt);
  for (size_t i = 0; i < in.img.size(); ++i) in.img[i] = std::cos(0.11 * i + salt);
  return in;
}

TEST(Service, EncodeEqualsInProcessModel) {
  std::string root = temp_dir("encode");
  auto cfg = tiny_config();
  std::string id = make_checkpoint(root, "run", 1, 11, cfg);
  // lisa encodes to z_e, the encoder's output before quantisation; it has no log-variance.
  auto lisa_cfg = tiny_config(trainer::ModelKind::kLisa);
  std::string lisa = make_checkpoint(root, "lisa", 1, 12, lisa_cfg);
  DdsOptions dds = test_dds("encode");
  ServerThread server(server_options(root, dds));
  auto client = connect_client(dds, "encoder");
  ASSERT_TRUE(client);
  for (const auto& [ck, c] : {std::pair{id, cfg}, std::pair{lisa, lisa_cfg}}) {
    SCOPED_TRACE(ck);
    EncodeInput in = encode_input(c, 3, 1);
    std::vector<float> lang(size_t(3) * c.T, 0.0f);
    if (c.task_aware) in.lang = lang;  // required; zeros, as the server fills them otherwise
    auto got = client->encode(ck, in);
    ASSERT_TRUE(got.ok()) << got.status().to_string();
    EXPECT_EQ(got.value().batch, 3u);
    EXPECT_EQ(got.value().dz, uint32_t(c.dz));

    auto model = trainer::load_model(root + "/" + ck + "/model.safetensors");
    ASSERT_TRUE(model.ok());
    const bool vq = c.kind == trainer::ModelKind::kLisa;
    std::vector<float> mean(3 * c.dz), logvar(vq ? 0 : 3 * c.dz);
    trainer::Inputs<float> x;
    x.B = 3;
    x.actions = in.actions.data();
    x.img = in.img.data();
    x.lang = lang.data();
    model.value()->ata_encode(x, mean.data(), vq ? nullptr : logvar.data());
    EXPECT_EQ(got.value().mean, mean);
    EXPECT_EQ(got.value().logvar, logvar);
  }

  // Round-trip latency of one window (p50/p99 over 200 requests).
  EncodeInput one = encode_input(cfg, 1, 2);
  std::vector<double> us;
  for (int i = 0; i < 200; ++i) {
    auto t0 = std::chrono::steady_clock::now();
    ASSERT_TRUE(client->encode(id, one).ok());
    us.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(us.begin(), us.end());
  std::printf("encode round trip, 1 window (d=%d tiny test model): p50 %.0f us, p99 %.0f us\n", cfg.d, us[100],
              us[198]);
}

TEST(Service, HostileRequestsGetDocumentedErrors) {
  std::string root = temp_dir("hostile");
  auto cfg = tiny_config();
  std::string id = make_checkpoint(root, "run", 1, 3, cfg);
  DdsOptions dds = test_dds("hostile");
  ServerThread server(server_options(root, dds));
  auto client = connect_client(dds, "hostile");
  ASSERT_TRUE(client);
  auto code = [](const Result<std::pair<int32_t, std::string>>& r) { return r.ok() ? r.value().first : -1; };
  EXPECT_EQ(code(client->raw_fetch("no/such", "model.safetensors", 0, 1)), rold_dds_ERR_UNKNOWN_CHECKPOINT);
  EXPECT_EQ(code(client->raw_fetch(id, "../../etc/passwd", 0, 1)), rold_dds_ERR_UNKNOWN_FILE);
  EXPECT_EQ(code(client->raw_fetch(id, "model.safetensors", 0, 0)), rold_dds_ERR_OVERSIZE);
  EXPECT_EQ(code(client->raw_fetch(id, "model.safetensors", 0, 100000)), rold_dds_ERR_OVERSIZE);
  EXPECT_EQ(code(client->raw_fetch(id, "model.safetensors", 1u << 30, 1)), rold_dds_ERR_BAD_REQUEST);
  EXPECT_EQ(code(client->raw_fetch("", "model.safetensors", 0, 1)), rold_dds_ERR_BAD_REQUEST);
  EXPECT_EQ(code(client->raw_fetch(std::string(5000, 'x'), "f", 0, 1)), rold_dds_ERR_BAD_REQUEST);

  auto enc_err = [&](const std::string& ck, const EncodeInput& in) {
    auto r = client->encode(ck, in);
    EXPECT_FALSE(r.ok());
    return r.status().to_string();
  };
  EncodeInput good = encode_input(cfg, 2, 0);
  EXPECT_NE(enc_err("missing", good).find("UNKNOWN_CHECKPOINT"), std::string::npos);
  EncodeInput zero = good;
  zero.batch = 0;
  EXPECT_NE(enc_err(id, zero).find("OVERSIZE: batch must be 1..1024, got 0"), std::string::npos);
  EncodeInput huge = good;
  huge.batch = 5000;
  EXPECT_NE(enc_err(id, huge).find("OVERSIZE"), std::string::npos);
  EncodeInput short_actions = good;
  short_actions.actions.pop_back();
  EXPECT_NE(enc_err(id, short_actions).find("BAD_REQUEST: actions has 55 floats, expected 56"), std::string::npos);
  EncodeInput lie = good;
  lie.batch = 3;  // sizes say 2
  EXPECT_NE(enc_err(id, lie).find("BAD_REQUEST"), std::string::npos);
  EncodeInput no_img = good;
  no_img.img.clear();
  EXPECT_NE(enc_err(id, no_img).find("BAD_REQUEST: img has 0 floats"), std::string::npos);
  EncodeInput nan = good;
  nan.actions[7] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_NE(enc_err(id, nan).find("NOT_FINITE"), std::string::npos);
  EncodeInput inf = good;
  inf.img[3] = std::numeric_limits<float>::infinity();
  EXPECT_NE(enc_err(id, inf).find("NOT_FINITE"), std::string::npos);

  // latents and act: tests/server/latents_act_test.cc.
  // Still serving after all that.
  EXPECT_TRUE(client->encode(id, good).ok());
}

TEST(Service, FloodIsAnsweredWithinInFlightLimits) {
  std::string root = temp_dir("flood");
  auto cfg = tiny_config();
  std::string id = make_checkpoint(root, "run", 1, 3, cfg);
  DdsOptions dds = test_dds("flood");
  ServiceOptions so = server_options(root, dds);
  so.workers = 1;
  so.max_inflight_per_client = 2;
  so.queue_capacity = 8;
  ServerThread server(so);
  auto flooder = connect_client(dds, "flooder");
  auto polite = connect_client(dds, "polite");
  ASSERT_TRUE(flooder && polite);
  EncodeInput big = encode_input(cfg, 256, 4);
  const int n = 200;
  for (int i = 0; i < n; ++i) ASSERT_TRUE(flooder->send_encode(1000 + i, id, big).ok());
  // Another client is not starved by the flood.
  auto t0 = std::chrono::steady_clock::now();
  EXPECT_TRUE(polite->encode(id, encode_input(cfg, 1, 5)).ok());
  double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  auto replies = flooder->collect_encode_replies(n, 20000);
  ASSERT_TRUE(replies.ok());
  ASSERT_EQ(replies.value().size(), size_t(n)) << "every request gets a reply";
  int ok = 0, busy = 0;
  for (auto [rid, c] : replies.value()) {
    ok += c == rold_dds_ERR_OK;
    busy += c == rold_dds_ERR_BUSY;
  }
  EXPECT_EQ(ok + busy, n);
  EXPECT_GT(busy, 0) << "the in-flight limit of 2 must refuse part of a 200-request burst";
  EXPECT_GT(ok, 0);
  std::printf("flood of %d batch-256 encodes: %d served, %d BUSY; other client's encode took %.1f ms\n", n, ok, busy,
              ms);
}

// The limit itself is exercised by tests/reliability/flood_test.cc (samples over it are
// dropped by DDS, in another process); here its range.
TEST(Service, RefusesARequestSizeLimitOutOfRange) {
  std::string root = temp_dir("max-request");
  for (size_t bytes : {size_t(0), (size_t(1) << 20) - 1, (size_t(2047) << 20) + 1}) {
    ServiceOptions so = server_options(root, test_dds("max-request"));
    so.max_request_bytes = bytes;
    Service service(so);
    Status st = service.start();
    EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
    EXPECT_EQ(st.message(),
              "max_request_bytes must be 1048576..2146435072, got " + std::to_string(bytes));
  }
}

TEST(Service, RelaysTrainingStatus) {
  std::string root = temp_dir("status");
  std::string status = root + "/status.json";
  ASSERT_TRUE(shards::write_file_atomic(status, R"({"step": 4242, "loss": 0.5, "phase": "lpg"})").ok());
  DdsOptions dds = test_dds("status");
  ServiceOptions so = server_options(root, dds);
  so.status_file = status;
  ServerThread server(so);
  auto client = connect_client(dds, "watcher");
  ASSERT_TRUE(client);
  auto s = client->status();
  ASSERT_TRUE(s.ok()) << s.status().to_string();
  EXPECT_EQ(s.value().step, 4242);
  EXPECT_DOUBLE_EQ(s.value().loss, 0.5);
  EXPECT_EQ(s.value().phase, "lpg");
  EXPECT_NE(s.value().json.find("4242"), std::string::npos);
  EXPECT_NEAR(double(s.value().updated_unix_ms), double(unix_ms_now()), 600e3) << "Unix ms";
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ASSERT_TRUE(shards::write_file_atomic(status, R"({"step": 4300, "loss": 0.4, "phase": "lpg"})").ok());
  auto s2 = client->status();
  ASSERT_TRUE(s2.ok());
  EXPECT_EQ(s2.value().step, 4300);
}

TEST(Service, WarnsWhenAnotherServerAppearsLater) {
  // Started together (no start-up check), each sees the other's catalog writer appear.
  std::string root = temp_dir("rival-late");
  make_checkpoint(root, "run", 1, 1);
  DdsOptions dds = test_dds("rival-late");
  ServerThread a(server_options(root, dds));
  ServerThread b(server_options(root, dds));
  for (int i = 0;
       i < 250 && (a.service().counters().rival_servers_seen == 0 || b.service().counters().rival_servers_seen == 0);
       ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_EQ(a.service().counters().rival_servers_seen, 1u);
  EXPECT_EQ(b.service().counters().rival_servers_seen, 1u);
  // A server on another partition is not a rival.
  DdsOptions elsewhere = dds;
  elsewhere.partition += "-other";
  ServerThread c(server_options(root, elsewhere));
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  EXPECT_EQ(c.service().counters().rival_servers_seen, 0u);
  EXPECT_EQ(a.service().counters().rival_servers_seen, 1u);
}

}  // namespace
}  // namespace rold::server
