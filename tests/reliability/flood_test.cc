// The server under load, asserted (issue 17 item 2; docs/reliability.md, "The server under
// load"). `rold serve` in its own process over a tiny ACT and a tiny ATA checkpoint; a
// well-behaved client (this process) measures its idle act latency, then keeps acting while
// K flooder processes (tests/reliability/flooder.cc) send together 10,000 malformed and
// oversized requests on every request topic. Asserted, not printed:
//   - every flood request that got a reply got an error, every one that should have a reply
//     (a client id of 1..256 characters, a sample under max_request_bytes) got one, and the
//     samples over max_request_bytes were dropped by DDS (each logged) and got none;
//   - the server's VmRSS, sampled every 20 ms during the flood, stays under idle + kRssMarginMiB;
//   - the good client's p99 under flood <= kFactor x its idle p99 + kSlackMs; it gets no error.
// The ROLD_FLOOD_* variables (below and in flooder.cc) and ROLD_FLOOD_SERVE_ARGS (extra
// `rold serve` flags) exist to show that the assertions can fail (docs/reliability.md).
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "rold/server/client.h"
#include "server/server_testing.h"

namespace rold::server {
namespace {

using namespace testing;  // NOLINT: the server fixtures

constexpr int kFlooders = 4;
constexpr int kFloodRequests = 10000;  // together (ROLD_FLOOD_REQUESTS for experiments)
constexpr int kIdleActs = 1000;
constexpr auto kPeriod = std::chrono::milliseconds(2);
// The server's default max_request_bytes: the flood sends payloads of 4 x it (dropped by DDS)
// and just under it (accepted, then refused by the server).
constexpr size_t kLimitBytes = size_t(16) << 20;
// The bounds (docs/reliability.md, "The server under load", explains them). p99 under flood
// <= kFactor x idle p99 + kSlackMs: measured ratios 5.5-7.4 on this loaded 2-core machine.
constexpr double kFactor = 16.0;  // ROLD_FLOOD_FACTOR
constexpr double kSlackMs = 5.0;  // ROLD_FLOOD_SLACK_MS
// RSS: each flooder's payload near the limit held at most three times at once (Cyclone's
// reassembly buffer, the deserialized sample, the job's copy) plus once more in what malloc
// keeps after freeing: 4 flooders x 4 x 16 MiB.
constexpr double kRssMarginMiB = 4.0 * kFlooders * (kLimitBytes >> 20);  // ROLD_FLOOD_RSS_MARGIN_MIB

std::string text_of(const std::string& path) {
  auto t = shards::read_file(path);
  return t.ok() ? t.value() : "";
}

double env_or(const char* name, double fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atof(v) : fallback;
}

// VmRSS of pid in MiB, or -1 when it cannot be read (the process is gone).
double rss_mib(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmRSS:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;
  return -1;
}

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  size_t i = static_cast<size_t>(std::ceil(p * v.size())) - 1;
  return v[std::min(i, v.size() - 1)];
}

std::vector<std::string> split_words(const char* s) {
  std::vector<std::string> out;
  std::istringstream in(s ? s : "");
  for (std::string w; in >> w;) out.push_back(w);
  return out;
}

TEST(Flood, ErrorsForTheFloodBoundedMemoryAndTheGoodClientServed) {
  const std::string root = temp_dir("load-flood");
  const trainer::ModelConfig act_cfg = tiny_config(trainer::ModelKind::kAct);
  const trainer::ModelConfig ata_cfg = tiny_config(trainer::ModelKind::kAta);
  ASSERT_EQ(ServiceOptions{}.max_request_bytes, kLimitBytes);
  // flooder.cc's requests are sized for these shapes.
  ASSERT_EQ(act_cfg.n_img * act_cfg.F, 16);
  ASSERT_EQ(act_cfg.T, 8);
  ASSERT_EQ(act_cfg.S, 0);
  const std::string act_id = make_checkpoint(root + "/ckpt", "act", 1, 5, act_cfg);
  const std::string ata_id = make_checkpoint(root + "/ckpt", "ata", 1, 6, ata_cfg);
  DdsOptions dds = test_dds("flood");
  std::vector<std::string> args = {"--checkpoints", root + "/ckpt", "--quiet"};
  for (const auto& w : split_words(std::getenv("ROLD_FLOOD_SERVE_ARGS"))) args.push_back(w);
  ServeProcess server(dds, args, root + "/serve.log");
  ASSERT_GT(server.pid(), 0);

  auto client = connect_client(dds, "good-client", 20000);
  ASSERT_TRUE(client);
  auto list = client->checkpoints();
  ASSERT_TRUE(list.ok()) << list.status().to_string();
  ASSERT_EQ(list.value().size(), 2u) << server.log();

  ActInput in;
  in.steps = 5;
  in.has_seed = true;
  in.img.assign(size_t(act_cfg.n_img) * act_cfg.F, 0.5f);
  in.lang.assign(act_cfg.T, 0.1f);
  // A control loop: one act every kPeriod (the time an act takes is what is measured), so that
  // the good client does not take the flooders' CPU in a busy loop.
  auto next = std::chrono::steady_clock::now();
  auto act_ms = [&](std::string* error) {
    std::this_thread::sleep_until(next);
    auto t0 = std::chrono::steady_clock::now();
    next = t0 + kPeriod;
    auto r = client->act(act_id, in);
    if (!r.ok()) *error = r.status().to_string();
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  };

  // Idle: after a warm-up (the model's first load), kIdleActs acts one after the other.
  std::string error;
  for (int i = 0; i < 20; ++i) act_ms(&error);
  ASSERT_EQ(error, "");
  std::vector<double> idle;
  for (int i = 0; i < kIdleActs; ++i) idle.push_back(act_ms(&error));
  ASSERT_EQ(error, "");
  const double idle_rss = rss_mib(server.pid());
  ASSERT_GT(idle_rss, 0);

  // The flood, while the good client acts and a thread samples the server's RSS.
  std::atomic<bool> flooding{true};
  std::atomic<double> peak_rss{idle_rss};
  std::atomic<int> rss_samples{0};
  std::thread sampler([&] {
    while (flooding) {
      double r = rss_mib(server.pid());
      if (r > peak_rss) peak_rss = r;
      ++rss_samples;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  });
  const int flood_requests = static_cast<int>(env_or("ROLD_FLOOD_REQUESTS", kFloodRequests));
  std::vector<pid_t> flooders;
  for (int k = 0; k < kFlooders; ++k) {
    const std::string out = root + "/flood-" + std::to_string(k) + ".json";
    flooders.push_back(spawn({ROLD_FLOODER, std::to_string(dds.domain_id), dds.partition, std::to_string(k),
                              std::to_string(flood_requests / kFlooders), act_id, ata_id, out, std::to_string(kLimitBytes)},
                             out + ".log"));
    ASSERT_GT(flooders.back(), 0) << "cannot start " << ROLD_FLOODER;
  }
  std::vector<double> loaded;
  std::vector<std::string> loaded_errors;
  const auto flood_start = std::chrono::steady_clock::now();
  std::vector<int> exits(kFlooders, -2);
  for (int done = 0; done < kFlooders;) {
    error.clear();
    double ms = act_ms(&error);
    if (!error.empty())
      loaded_errors.push_back(error);
    else
      loaded.push_back(ms);
    done = 0;
    for (int k = 0; k < kFlooders; ++k) {
      int st = 0;
      if (exits[k] == -2 && waitpid(flooders[k], &st, WNOHANG) == flooders[k])
        exits[k] = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      done += exits[k] != -2;
    }
    if (std::chrono::steady_clock::now() - flood_start > std::chrono::seconds(90)) break;
  }
  const double flood_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - flood_start).count();
  flooding = false;
  sampler.join();
  for (int k = 0; k < kFlooders; ++k)
    if (exits[k] == -2) exits[k] = wait_exit(flooders[k], 0);

  // ---- the flood: every reply an error, every request that should have one answered ----
  uint64_t sent = 0, write_failed = 0, no_reply = 0, expected = 0, replied = 0, ok = 0, over = 0, unexpected = 0;
  std::map<std::string, uint64_t> codes;
  for (int k = 0; k < kFlooders; ++k) {
    const std::string out = root + "/flood-" + std::to_string(k) + ".json";
    EXPECT_EQ(exits[k], 0) << "flooder " << k << " (90 s bound): " << text_of(out + ".log");
    auto j = nlohmann::json::parse(text_of(out), nullptr, false);
    EXPECT_TRUE(j.is_object()) << out;
    if (!j.is_object()) continue;
    sent += j["sent"].get<uint64_t>();
    write_failed += j["write_failed"].get<uint64_t>();
    no_reply += j["no_reply_expected"].get<uint64_t>();
    expected += j["expected"].get<uint64_t>();
    replied += j["replied"].get<uint64_t>();
    ok += j["ok"].get<uint64_t>();
    over += j["over_limit"].get<uint64_t>();
    unexpected += j["unexpected_replies"].get<uint64_t>();
    for (const auto& [c, n] : j["codes"].items()) codes[c] += n.get<uint64_t>();
    for (const auto& [name, v] : j["kinds"].items())
      EXPECT_EQ(v[0].get<uint64_t>() > 0, true) << "flooder " << k << " sent no " << name;
  }
  EXPECT_EQ(sent + write_failed, uint64_t(flood_requests / kFlooders * kFlooders));
  EXPECT_EQ(write_failed, 0u) << "flood writes refused by DDS (10 s blocking)";
  EXPECT_EQ(ok, 0u) << "a flood request was answered ERR_OK";
  EXPECT_EQ(replied, expected) << "flood requests with a valid client id that got no reply";
  EXPECT_EQ(codes.count("0"), 0u);
  // The samples over max_request_bytes: dropped by DDS on arrival, each logged, none answered.
  EXPECT_GT(over, 0u);
  EXPECT_EQ(unexpected, 0u) << "replies to requests over the size limit or with a bad client id";
  const std::string log = server.log();
  size_t dropped = 0;
  for (size_t at = 0; (at = log.find("dropping oversize", at)) != std::string::npos; ++at) ++dropped;
  EXPECT_EQ(dropped, over) << "samples over " << kLimitBytes << " bytes that DDS dropped (server log)";

  // ---- the server: alive, memory bounded ----
  const double rss_bound = idle_rss + env_or("ROLD_FLOOD_RSS_MARGIN_MIB", kRssMarginMiB);
  EXPECT_FALSE(server.exited()) << "the server died under the flood: " << server.log();
  EXPECT_GT(rss_samples.load(), 10);
  EXPECT_LT(peak_rss.load(), rss_bound) << "server VmRSS idle " << idle_rss << " MiB";

  // ---- the good client: no error, p99 within the factor ----
  EXPECT_TRUE(loaded_errors.empty()) << loaded_errors.size() << " errors, first: " << loaded_errors[0];
  const double factor = env_or("ROLD_FLOOD_FACTOR", kFactor);
  const double slack = env_or("ROLD_FLOOD_SLACK_MS", kSlackMs);
  const double idle_p99 = percentile(idle, 0.99), flood_p99 = percentile(loaded, 0.99);
  EXPECT_GE(loaded.size(), 50u) << "too few acts during the flood to measure a p99";
  EXPECT_LE(flood_p99, factor * idle_p99 + slack) << "idle p99 " << idle_p99 << " ms";

  std::string code_text;
  for (const auto& [c, n] : codes) {
    code_text += ' ';
    code_text += error_name(std::stoi(c));
    code_text += '=';
    code_text += std::to_string(n);
  }
  std::printf(
      "flood: %d flooders, %llu sent (%llu with no reply by the protocol, %llu of them over the size limit and"
      " dropped by DDS: %zu logged), %llu of %llu expected replies, %llu ok;%s\n"
      "flood: %.1f s; good client: idle p50 %.2f p99 %.2f ms (n=%zu), flood p50 %.2f p99 %.2f ms (n=%zu),"
      " ratio %.2f (bound %.1f x + %.0f ms), %zu errors\n"
      "flood: server VmRSS idle %.1f MiB, peak %.1f MiB (bound %.1f MiB, %d samples)\n",
      kFlooders, (unsigned long long)sent, (unsigned long long)no_reply, (unsigned long long)over, dropped,
      (unsigned long long)replied,
      (unsigned long long)expected, (unsigned long long)ok, code_text.c_str(), flood_s, percentile(idle, 0.5),
      idle_p99, idle.size(), percentile(loaded, 0.5), flood_p99, loaded.size(), flood_p99 / idle_p99, factor,
      slack, loaded_errors.size(), idle_rss, peak_rss.load(), rss_bound, rss_samples.load());
  EXPECT_EQ(server.stop(), 0) << server.log();
}

}  // namespace
}  // namespace rold::server
