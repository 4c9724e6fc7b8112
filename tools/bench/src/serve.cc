#include "rold/bench/serve.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "timing.h"
#include "rold/server/client.h"
#include "rold/server/dds.h"
#include "rold/server/security.h"
#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/checkpoint_dir.h"
#include "rold/trainer/policy.h"

extern char** environ;

namespace rold::bench {
namespace {

namespace fs = std::filesystem;

void print_latency(const char* what, const std::vector<double>& ms) {
  std::printf("  %-36s p50 %8.2f ms  p99 %8.2f ms  (n = %zu)\n", what, quantile(ms, 0.5), quantile(ms, 0.99),
              ms.size());
}

// Resident set of a process in MiB (/proc/PID/status VmRSS), -1 when unreadable.
double rss_mib(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");  // size 0 to stat: read by lines
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmRSS:", 0) == 0) return std::strtod(line.c_str() + 6, nullptr) / 1024.0;
  return -1;
}

// This binary with args, stdout and stderr to log; SIGTERM and reaped on destruction.
class Child {
 public:
  Child(const std::vector<std::string>& args, const std::string& log) {
    std::vector<std::string> argv = {"/proc/self/exe"};
    argv.insert(argv.end(), args.begin(), args.end());
    std::vector<char*> a;
    for (auto& s : argv) a.push_back(s.data());
    a.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_adddup2(&fa, 1, 2);
    if (posix_spawn(&pid_, a[0], &fa, nullptr, a.data(), environ) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&fa);
  }
  ~Child() {
    if (pid_ <= 0) return;
    kill(pid_, SIGTERM);
    for (int i = 0; i < 200; ++i, std::this_thread::sleep_for(std::chrono::milliseconds(50)))
      if (waitpid(pid_, nullptr, WNOHANG) == pid_) return;
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
  }
  pid_t pid() const { return pid_; }

 private:
  pid_t pid_ = -1;
};

// <dir>/<kind>/step-0000001 with an untrained model of the preset: the compute of a request
// does not depend on the weights.
Result<std::string> write_checkpoint(const std::string& dir, const std::string& preset, trainer::ModelKind kind) {
  ROLD_ASSIGN_OR_RETURN(auto cfg, trainer::ModelConfig::preset_config(preset, kind));
  ROLD_ASSIGN_OR_RETURN(auto model, trainer::Model<float>::create(cfg, 1));
  std::string id = std::string(trainer::model_kind_name(kind)) + "/" + trainer::checkpoint_name(1);
  fs::create_directories(dir + "/" + id);
  ROLD_RETURN_IF_ERROR(trainer::save_model(dir + "/" + id + "/model.safetensors", *model));
  ROLD_RETURN_IF_ERROR(trainer::write_checkpoint_state(dir + "/" + id, {{"step", 1}}, {trainer::kModelFile}));
  return id;
}

// B random windows with the model's shapes (actions in [-1, 1]).
server::EncodeInput random_windows(const trainer::ModelConfig& c, uint32_t B, std::mt19937_64& gen) {
  std::uniform_real_distribution<float> u(-1, 1);
  auto fill = [&](size_t n) {
    std::vector<float> v(n);
    for (auto& x : v) x = u(gen);
    return v;
  };
  server::EncodeInput in;
  in.batch = B;
  in.actions = fill(size_t(B) * c.h * c.A);
  if (!c.obs_agnostic) {
    in.img = fill(size_t(B) * c.n_img * c.F);
    in.state = fill(size_t(B) * c.S);
  }
  if (c.task_aware) in.lang = fill(size_t(B) * c.T);
  return in;
}

server::DdsOptions bench_dds(uint32_t domain, const std::string& partition) {
  server::DdsOptions o;
  o.domain_id = domain;
  o.partition = partition;
  return o;
}

Result<dds_entity_t> raw_endpoint(dds_entity_t participant, const server::DdsOptions& o, const char* topic,
                                  bool writer) {
  ROLD_ASSIGN_OR_RETURN(dds_entity_t t, server::create_topic(participant, &rold_dds_FetchChunk_desc, topic));
  dds_qos_t* pq = server::partition_qos(o.partition);
  dds_entity_t ps =
      writer ? dds_create_publisher(participant, pq, nullptr) : dds_create_subscriber(participant, pq, nullptr);
  dds_delete_qos(pq);
  dds_qos_t* q = server::reply_qos();
  dds_entity_t e = writer ? dds_create_writer(ps, t, q, nullptr) : dds_create_reader(ps, t, q, nullptr);
  dds_delete_qos(q);
  if (e < 0) return server::dds_status(e, std::string("raw endpoint ") + topic);
  return e;
}

constexpr const char* kPingTopic = "rold_bench_ping";
constexpr const char* kPongTopic = "rold_bench_pong";

// Takes the next sample of r into *out within timeout_ms (waitset-driven, as the client does).
bool take_chunk(dds_entity_t participant, dds_entity_t r, int64_t timeout_ms, uint64_t* request_id) {
  dds_entity_t ws = dds_create_waitset(participant);
  dds_entity_t rc = dds_create_readcondition(r, DDS_ANY_STATE);
  dds_waitset_attach(ws, rc, 0);
  bool got = false;
  for (auto end = Clock::now() + std::chrono::milliseconds(timeout_ms); !got && Clock::now() < end;) {
    void* s[1] = {nullptr};
    dds_sample_info_t info;
    if (dds_take(r, s, &info, 1, 1) > 0) {
      got = info.valid_data;
      if (got) *request_id = static_cast<const rold_dds_FetchChunk*>(s[0])->request_id;
      dds_return_loan(r, s, 1);
      continue;
    }
    dds_waitset_wait(ws, nullptr, 0, DDS_MSECS(50));
  }
  dds_delete(rc);
  dds_delete(ws);
  return got;
}

}  // namespace

Status run_serve_echo(uint32_t domain, const std::string& partition) {
  server::DdsOptions o = bench_dds(domain, partition);
  auto p = server::create_participant(o);
  if (!p.ok()) return p.status();
  auto r = raw_endpoint(p.value(), o, kPingTopic, false);
  auto w = raw_endpoint(p.value(), o, kPongTopic, true);
  if (!r.ok() || !w.ok()) return r.ok() ? w.status() : r.status();
  std::vector<uint8_t> payload(4096);
  bool seen = false;
  for (auto end = Clock::now() + std::chrono::minutes(10); Clock::now() < end;) {
    dds_subscription_matched_status_t m;
    dds_get_subscription_matched_status(r.value(), &m);
    if (seen && m.current_count == 0) break;
    seen = seen || m.current_count > 0;
    uint64_t id = 0;
    if (!take_chunk(p.value(), r.value(), 200, &id)) continue;
    rold_dds_FetchChunk c{};
    c.client_id = c.message = c.checkpoint_id = c.file = c.file_sha256 = const_cast<char*>("");
    c.request_id = id;
    c.data._maximum = c.data._length = static_cast<uint32_t>(payload.size());
    c.data._buffer = payload.data();
    dds_write(w.value(), &c);
  }
  dds_delete(p.value());
  return {};
}

namespace {

// Round trips of a 4 KiB sample to the echo process and back, on raw topics.
Result<std::vector<double>> ping_pong(const server::DdsOptions& o, int n, const std::string& scratch) {
  Child echo({"bench", "serve", "--echo", "--domain", std::to_string(o.domain_id), "--partition", o.partition},
             scratch + "/echo.log");
  if (echo.pid() <= 0) return io_error("cannot start the echo process");
  ROLD_ASSIGN_OR_RETURN(dds_entity_t p, server::create_participant(o));
  struct Delete {
    dds_entity_t e;
    ~Delete() { dds_delete(e); }
  } participant{p};
  ROLD_ASSIGN_OR_RETURN(dds_entity_t w, raw_endpoint(p, o, kPingTopic, true));
  ROLD_ASSIGN_OR_RETURN(dds_entity_t r, raw_endpoint(p, o, kPongTopic, false));
  for (auto end = Clock::now() + std::chrono::seconds(20);;
       std::this_thread::sleep_for(std::chrono::milliseconds(10))) {
    dds_publication_matched_status_t pm;
    dds_subscription_matched_status_t sm;
    dds_get_publication_matched_status(w, &pm);
    dds_get_subscription_matched_status(r, &sm);
    if (pm.current_count > 0 && sm.current_count > 0) break;
    if (Clock::now() > end) return io_error("the echo process did not match within 20 s");
  }
  std::vector<uint8_t> payload(4096, 0x5a);
  std::vector<double> ms;
  for (int i = 0; i < n; ++i) {
    rold_dds_FetchChunk c{};
    c.client_id = c.message = c.checkpoint_id = c.file = c.file_sha256 = const_cast<char*>("");
    c.request_id = static_cast<uint64_t>(i);
    c.data._maximum = c.data._length = static_cast<uint32_t>(payload.size());
    c.data._buffer = payload.data();
    auto t0 = Clock::now();
    dds_write(w, &c);
    uint64_t id = ~0ull;
    while (id != static_cast<uint64_t>(i))
      if (!take_chunk(p, r, 10000, &id)) return io_error("no pong within 10 s");
    ms.push_back(ms_since(t0));
  }
  return ms;
}

struct ClientFigures {
  std::vector<double> ms;
  int errors = 0, timeouts = 0;
};

}  // namespace

Status run_serve_bench(ServeBenchOptions f) {
  std::string scratch = (fs::temp_directory_path() / ("rold-bench-serve-" + std::to_string(::getpid()))).string();
  fs::create_directories(scratch);
  struct Remove {
    std::string dir;
    ~Remove() { fs::remove_all(dir); }
  } remove{scratch};
  if (f.checkpoints.empty()) {
    f.checkpoints = scratch + "/checkpoints";
    auto ata = write_checkpoint(f.checkpoints, f.preset, trainer::ModelKind::kAta);
    auto lpg = write_checkpoint(f.checkpoints, f.preset, trainer::ModelKind::kLpg);
    if (!ata.ok() || !lpg.ok()) return ata.ok() ? lpg.status() : ata.status();
    if (f.encode_id.empty()) f.encode_id = ata.value();
    if (f.act_id.empty()) f.act_id = lpg.value();
  }
  if (f.encode_id.empty() || f.act_id.empty())
    return invalid_argument("with --checkpoints, give --encode and --act ids");
  auto enc_model = trainer::load_model(f.checkpoints + "/" + f.encode_id + "/model.safetensors");
  auto act_model = trainer::load_model(f.checkpoints + "/" + f.act_id + "/model.safetensors");
  if (!enc_model.ok() || !act_model.ok()) return enc_model.ok() ? act_model.status() : enc_model.status();
  const trainer::ModelConfig enc = enc_model.value()->config(), act = act_model.value()->config();
  enc_model.value().reset();
  act_model.value().reset();

  const server::DdsOptions dds =
      bench_dds(100 + static_cast<uint32_t>(::getpid() % 120), "rold-bench-" + std::to_string(::getpid()));
  std::vector<std::string> serve = {
      "serve",       "--checkpoints", f.checkpoints, "--domain", std::to_string(dds.domain_id),
      "--partition", dds.partition,   "--quiet"};
  if (!f.shards.empty()) serve.insert(serve.end(), {"--shards", f.shards});
  server::ClientOptions co;
  co.dds = dds;
  const std::string id_prefix = f.security ? "client1/" : "";
  if (f.security) {
    server::SecurityInitOptions so;
    so.partition = dds.partition;
    so.clients = {"client1"};
    ROLD_RETURN_IF_ERROR(server::security_init(scratch + "/sec", so));
    serve.insert(serve.end(), {"--security", scratch + "/sec"});
    co.dds.security_dir = scratch + "/sec";
    co.dds.identity = "client1";
  }
  Child server(serve, scratch + "/serve.log");
  if (server.pid() <= 0) return io_error("cannot start rold serve");
  co.client_id = id_prefix + "bench-main";
  co.timeout_ms = 30000;
  auto client = server::Client::connect(co);
  if (!client.ok()) return client.status();
  auto& c = *client.value();
  std::printf("rold bench serve: `rold serve` child process over loopback, domain %u, partition '%s', 2 workers%s\n",
              dds.domain_id, dds.partition.c_str(), f.security ? ", DDS Security (identity client1)" : "");
  std::printf("  encode: %s (%s d=%d h=%d A=%d F=%d T=%d dz=%d); act: %s (%s)\n", f.encode_id.c_str(),
              trainer::model_kind_name(enc.kind), enc.d, enc.h, enc.A, enc.F, enc.T, enc.dz, f.act_id.c_str(),
              trainer::model_kind_name(act.kind));
  std::mt19937_64 gen(1);

  // ---- sequential round trips (after one warm-up request: the model load) ----
  double rss_start = rss_mib(server.pid());
  for (uint32_t B : {1u, 256u}) {
    server::EncodeInput in = random_windows(enc, B, gen);
    if (auto r = c.encode(f.encode_id, in); !r.ok()) return r.status();
    std::vector<double> ms;
    for (int i = 0; i < (B == 1 ? f.samples : std::max(10, f.samples / 5)); ++i) {
      auto t0 = Clock::now();
      if (auto r = c.encode(f.encode_id, in); !r.ok()) return r.status();
      ms.push_back(ms_since(t0));
    }
    print_latency(B == 1 ? "encode, 1 window" : "encode, batch of 256 windows", ms);
  }
  {
    std::vector<double> ms;
    for (int i = 0; i <= f.samples; ++i) {
      auto t0 = Clock::now();
      auto r = c.raw_fetch(f.encode_id, trainer::kModelFile, 0, 1);
      if (!r.ok()) return r.status();
      if (r.value().first != rold_dds_ERR_OK) return server::reply_status(r.value().first, r.value().second);
      if (i > 0) ms.push_back(ms_since(t0));
    }
    print_latency("fetch, 1 chunk of 60 KiB", ms);
  }
  if (f.security) {
    std::printf("  Cyclone ping-pong: not measured under --security\n");
  } else {
    auto pp = ping_pong(dds, f.samples, scratch);
    if (!pp.ok()) return pp.status();
    print_latency("Cyclone ping-pong, 4 KiB (reference)", pp.value());
  }

  if (f.shards.empty()) {
    std::printf("  latents/s: not measured (give --shards ROOT --shard-set SET)\n");
  } else {
    server::LatentsQuery q;
    q.shard_set = f.shard_set;
    q.n = f.latents;
    for (int run = 0; run < 2; ++run) {  // the first includes the shard set's opening
      auto t0 = Clock::now();
      auto r = c.latents(f.encode_id, q);
      if (!r.ok()) return r.status();
      double s = ms_since(t0) / 1000;
      std::printf("  latents streamed%-20s %8.0f /s  (%zu latents in %.2f s, %u batches)\n",
                  run ? ", again:" : ", first:", r.value().labels.size() / s, r.value().labels.size(), s,
                  r.value().batches);
    }
  }

  for (const char* sampler : {"ddim", "ode"}) {
    server::ActInput in;
    in.sampler = sampler;
    in.steps = 50;
    in.has_seed = true;
    std::normal_distribution<float> normal;
    if (!act.obs_agnostic) {
      in.img.resize(size_t(act.n_img) * act.F);
      for (auto& v : in.img) v = normal(gen);
      in.state.resize(size_t(act.S));
      for (auto& v : in.state) v = normal(gen);
    }
    in.lang.assign(size_t(act.T), 0.0f);
    std::vector<double> ms;
    for (int i = 0; i <= std::max(5, f.samples / 5); ++i) {
      in.seed = static_cast<uint64_t>(i);
      auto t0 = Clock::now();
      if (auto r = c.act(f.act_id, in); !r.ok()) return r.status();
      if (i > 0) ms.push_back(ms_since(t0));  // the first loads the model
    }
    char ode[64];
    std::snprintf(ode, sizeof ode, "act, ODE (tol %g)", trainer::SampleOptions{}.tol);
    print_latency(std::string(sampler) == "ddim" ? "act, DDIM-50" : ode, ms);
  }

  // ---- concurrent clients, each with its own participant and client id ----
  std::vector<std::unique_ptr<server::Client>> clients;
  for (int k = 0; k < f.clients; ++k) {
    co.client_id = id_prefix + "bench-" + std::to_string(k);
    co.timeout_ms = 10000;
    auto ck = server::Client::connect(co);
    if (!ck.ok()) return ck.status();
    clients.push_back(std::move(ck).value());
  }
  double rss_before = rss_mib(server.pid());
  std::vector<ClientFigures> figs(clients.size());
  std::atomic<bool> go{false};
  std::vector<std::thread> threads;
  auto end =
      Clock::now() + std::chrono::milliseconds(static_cast<int64_t>(f.seconds * 1000)) + std::chrono::milliseconds(50);
  for (size_t k = 0; k < clients.size(); ++k)
    threads.emplace_back([&, k] {
      std::mt19937_64 g(k + 100);
      server::EncodeInput in = random_windows(enc, 1, g);
      while (!go) std::this_thread::yield();
      while (Clock::now() < end) {
        auto t0 = Clock::now();
        auto r = clients[k]->encode(f.encode_id, in);
        if (r.ok())
          figs[k].ms.push_back(ms_since(t0));
        else if (r.status().message().find("no reply within") != std::string::npos)
          ++figs[k].timeouts;
        else
          ++figs[k].errors;
      }
    });
  auto t0 = Clock::now();
  go = true;
  for (auto& t : threads) t.join();
  double wall = ms_since(t0) / 1000;
  double rss_after = rss_mib(server.pid());
  std::vector<double> all;
  size_t lo = SIZE_MAX, hi = 0;
  int errors = 0, timeouts = 0;
  for (const auto& fg : figs) {
    all.insert(all.end(), fg.ms.begin(), fg.ms.end());
    lo = std::min(lo, fg.ms.size());
    hi = std::max(hi, fg.ms.size());
    errors += fg.errors;
    timeouts += fg.timeouts;
  }
  std::printf(
      "  %d concurrent clients, encode of 1 window for %.1f s: %.0f requests/s, p50 %.2f ms, p99 %.2f ms, max %.2f ms,"
      " %d errors, %d timeouts\n",
      f.clients, wall, all.size() / wall, quantile(all, 0.5), quantile(all, 0.99), quantile(all, 1.0), errors,
      timeouts);
  std::printf("    fairness: completed per client min %zu, max %zu (min/max %.2f)\n", lo, hi,
              hi ? double(lo) / double(hi) : 0.0);
  std::printf("    per client (completed p50/p99/max ms):");
  for (size_t k = 0; k < figs.size(); ++k)
    std::printf("%s %zu %.1f/%.1f/%.1f", k % 4 ? "," : "\n     ", figs[k].ms.size(), quantile(figs[k].ms, 0.5),
                quantile(figs[k].ms, 0.99), quantile(figs[k].ms, 1.0));
  std::printf("\n  server RSS: %.1f MiB at start, %.1f MiB before the concurrent clients, %.1f MiB after\n", rss_start,
              rss_before, rss_after);
  return {};
}

}  // namespace rold::bench
