// `rold serve`: the DDS service (server/PROTOCOL.md); `rold query checkpoints|fetch|status`:
// its clients; `rold security init`: the CA, identities and signed documents for DDS
// Security. Thin over rold_server.
#include <signal.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <memory>
#include <thread>

#include <yaml-cpp/yaml.h>

#include "commands.h"
#include "rold/server/client.h"
#include "rold/server/security.h"
#include "rold/server/service.h"
#include "rold/shards/file_io.h"

namespace rold::tools {
namespace {

namespace fs = std::filesystem;

struct DdsFlags {
  uint32_t domain = 0;
  std::string partition = "rold";
  std::string security;
  std::string identity;
  bool any_interface = false;
};

void add_dds_flags(CLI::App* app, DdsFlags* f, const std::string& default_identity) {
  f->identity = default_identity;
  app->add_option("--domain", f->domain, "DDS domain id (0..230)")->check(CLI::Range(0, 230));
  app->add_option("--partition", f->partition, "DDS partition");
  app->add_option("--security", f->security, "directory made by `rold security init`");
  app->add_option("--identity", f->identity, "identity under the security directory");
}

server::DdsOptions dds_options(const DdsFlags& f) {
  server::DdsOptions o;
  o.domain_id = f.domain;
  o.partition = f.partition;
  o.security_dir = f.security;
  o.identity = f.identity;
  o.loopback_only = !f.any_interface;
  return o;
}

// ---- serve --------------------------------------------------------------------------------

struct ServeFlags {
  server::ServiceOptions options;
  DdsFlags dds;
  std::string config;
};

// YAML: domain, partition, workers, queue_capacity, max_inflight_per_client, rescan_ms,
// max_cached_models, loopback_only, cyclone_xml (docs/server.md). Flags given on the
// command line win over the file.
Status apply_config(const std::string& path, ServeFlags* f, CLI::App* app) {
  YAML::Node y;
  try {
    y = YAML::LoadFile(path);
  } catch (const std::exception& e) {
    return invalid_argument("config " + path + ": " + e.what());
  }
  if (!y.IsMap()) return invalid_argument("config " + path + ": expected a mapping");
  static const char* known[] = {"domain", "partition", "workers", "queue_capacity",
                                "max_inflight_per_client", "rescan_ms", "max_cached_models",
                                "loopback_only", "cyclone_xml", "status", "shards"};
  try {
    for (const auto& kv : y) {
      std::string k = kv.first.as<std::string>();
      if (std::find(std::begin(known), std::end(known), k) == std::end(known))
        return invalid_argument("config " + path + ": unknown key '" + k + "'");
    }
    auto& o = f->options;
    if (y["domain"] && app->count("--domain") == 0) f->dds.domain = y["domain"].as<uint32_t>();
    if (y["partition"] && app->count("--partition") == 0) f->dds.partition = y["partition"].as<std::string>();
    if (y["workers"] && app->count("--workers") == 0) o.workers = y["workers"].as<int>();
    if (y["queue_capacity"]) o.queue_capacity = y["queue_capacity"].as<size_t>();
    if (y["max_inflight_per_client"] && app->count("--max-inflight") == 0)
      o.max_inflight_per_client = y["max_inflight_per_client"].as<int>();
    if (y["rescan_ms"]) o.rescan_ms = y["rescan_ms"].as<int>();
    if (y["max_cached_models"]) o.max_cached_models = y["max_cached_models"].as<size_t>();
    if (y["loopback_only"]) f->dds.any_interface = !y["loopback_only"].as<bool>();
    if (y["cyclone_xml"]) o.dds.config_xml = y["cyclone_xml"].as<std::string>();
    if (y["status"] && app->count("--status") == 0) o.status_file = y["status"].as<std::string>();
    if (y["shards"] && app->count("--shards") == 0) o.shards_dir = y["shards"].as<std::string>();
  } catch (const std::exception& e) {
    return invalid_argument("config " + path + ": " + e.what());
  }
  if (f->dds.domain > 230) return invalid_argument("config " + path + ": domain must be 0..230");
  return Status::ok_status();
}

// The one process-wide datum a signal handler may touch.
volatile std::sig_atomic_t g_stop_signal = 0;
extern "C" void on_stop_signal(int signo) { g_stop_signal = signo; }

int run_serve(ServeFlags& f, CLI::App* app) {
  if (!f.config.empty()) {
    Status st = apply_config(f.config, &f, app);
    if (!st.ok()) return report_failure("serve", st);
  }
  std::string extra_xml = f.options.dds.config_xml;
  f.options.dds = dds_options(f.dds);
  f.options.dds.config_xml = extra_xml;
  // SIGTERM/SIGINT set a flag (all a handler may do); a watcher thread turns it into
  // service.stop() (orderly: finish queued requests, dispose the catalog, exit 0). A handler
  // rather than a blocked mask: libraries loaded before main (OpenBLAS) own threads that
  // would otherwise take the signal with its default action.
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  server::Service service(f.options);
  Status st = service.start();
  if (!st.ok()) return report_failure("serve", st);
  std::atomic<bool> done{false};
  std::thread waiter([&] {
    while (!done) {
      if (g_stop_signal != 0) {
        service.stop();
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  });
  st = service.run();
  done = true;
  waiter.join();
  if (!st.ok()) return report_failure("serve", st);
  std::fprintf(stderr, "rold serve: exit after %s\n", g_stop_signal == SIGINT ? "SIGINT" : "SIGTERM");
  return kExitOk;
}

// ---- query --------------------------------------------------------------------------------

struct QueryFlags {
  DdsFlags dds;
  int64_t timeout_ms = 10000;
  std::string id, file = "model.safetensors", out = ".";
  bool all_files = false;
};

Result<std::unique_ptr<server::Client>> connect(const QueryFlags& f) {
  server::ClientOptions co;
  co.dds = dds_options(f.dds);
  co.timeout_ms = f.timeout_ms;
  return server::Client::connect(co);
}

std::string iso_time(int64_t unix_ms) {
  time_t t = static_cast<time_t>(unix_ms / 1000);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  return buf;
}

int run_query_checkpoints(const QueryFlags& f) {
  auto c = connect(f);
  if (!c.ok()) return report_failure("query checkpoints", c.status());
  auto list = c.value()->checkpoints();
  if (!list.ok()) return report_failure("query checkpoints", list.status());
  std::printf("%-40s %-11s %-7s %10s %10s %12s  %-20s %s\n", "id", "kind", "preset", "step",
              "val_loss", "bytes", "created", "sha256");
  for (const auto& m : list.value()) {
    std::string loss = std::isnan(m.val_loss) ? "-" : std::to_string(m.val_loss);
    std::printf("%-40s %-11s %-7s %10lld %10s %12llu  %-20s %s\n", m.id.c_str(), m.model_kind.c_str(),
                m.preset.c_str(), static_cast<long long>(m.step), loss.c_str(),
                static_cast<unsigned long long>(m.size), iso_time(m.created_unix_ms).c_str(),
                m.sha256.substr(0, 16).c_str());
  }
  return kExitOk;
}

int run_query_fetch(const QueryFlags& f) {
  auto c = connect(f);
  if (!c.ok()) return report_failure("query fetch", c.status());
  std::vector<std::string> files = {f.file};
  if (f.all_files) files = {"model.safetensors", "state.json"};
  std::error_code ec;
  fs::create_directories(f.out, ec);
  for (const auto& name : files) {
    auto t0 = std::chrono::steady_clock::now();
    std::string out = (fs::path(f.out) / name).string();
    auto r = c.value()->fetch(f.id, name, out);
    if (!r.ok()) return report_failure("query fetch", r.status());
    double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("%s: %llu bytes, %u chunks received (resumed from chunk %u), sha256 verified, %.1f MB/s\n",
                out.c_str(), static_cast<unsigned long long>(r.value().bytes), r.value().chunks_received,
                r.value().resumed_from, r.value().bytes / 1e6 / std::max(s, 1e-6));
  }
  return kExitOk;
}

int run_query_status(const QueryFlags& f) {
  auto c = connect(f);
  if (!c.ok()) return report_failure("query status", c.status());
  auto s = c.value()->status();
  if (!s.ok()) return report_failure("query status", s.status());
  std::printf("run %s: step %lld, loss %g, phase %s, updated %s\n%s\n", s.value().run.c_str(),
              static_cast<long long>(s.value().step), s.value().loss, s.value().phase.c_str(),
              iso_time(s.value().updated_unix_ms).c_str(), s.value().json.c_str());
  return kExitOk;
}

// ---- security -----------------------------------------------------------------------------

struct SecurityFlags {
  std::string dir;
  std::vector<std::string> clients = {"client1", "client2"};
};

}  // namespace

void add_serve_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<ServeFlags>();
  CLI::App* serve = root.add_subcommand("serve", "serve checkpoints and training status over DDS (loopback only by default)");
  serve->add_option("--checkpoints", f->options.checkpoints_dir, "directory of checkpoints (*/model.safetensors + state.json)")->required();
  serve->add_option("--status", f->options.status_file, "training status JSON file to relay");
  serve->add_option("--shards", f->options.shards_dir, "root of shard sets for latents queries");
  serve->add_option("--config", f->config, "YAML service configuration (docs/server.md)");
  serve->add_option("--workers", f->options.workers, "worker threads")->check(CLI::Range(1, 64));
  serve->add_option("--max-inflight", f->options.max_inflight_per_client, "in-flight requests per client")->check(CLI::Range(1, 1024));
  serve->add_flag("--quiet", [f](int64_t) { f->options.log = false; }, "no event lines on stderr");
  add_dds_flags(serve, &f->dds, "server");
  serve->callback([f, serve, action] { *action = [f, serve] { return run_serve(*f, serve); }; });

  auto q = std::make_shared<QueryFlags>();
  CLI::App* query = root.add_subcommand("query", "ask a running `rold serve`");
  query->require_subcommand(1);
  auto common = [&](CLI::App* a) {
    add_dds_flags(a, &q->dds, "client1");
    a->add_option("--timeout-ms", q->timeout_ms, "wait this long for the server and each reply");
  };
  CLI::App* list = query->add_subcommand("checkpoints", "list the checkpoint catalog");
  common(list);
  list->callback([q, action] { *action = [q] { return run_query_checkpoints(*q); }; });
  CLI::App* fetch = query->add_subcommand("fetch", "fetch a checkpoint's file (resumable, checksummed)");
  fetch->add_option("id", q->id, "checkpoint id")->required();
  fetch->add_option("--out", q->out, "output directory");
  fetch->add_option("--file", q->file, "model.safetensors or state.json");
  fetch->add_flag("--all", q->all_files, "both files");
  common(fetch);
  fetch->callback([q, action] { *action = [q] { return run_query_fetch(*q); }; });
  CLI::App* status = query->add_subcommand("status", "the relayed training status");
  common(status);
  status->callback([q, action] { *action = [q] { return run_query_status(*q); }; });

  auto s = std::make_shared<SecurityFlags>();
  CLI::App* sec = root.add_subcommand("security", "DDS Security material");
  sec->require_subcommand(1);
  CLI::App* init = sec->add_subcommand("init", "create a CA, identities and signed governance/permissions");
  init->add_option("dir", s->dir, "output directory (new or empty)")->required();
  init->add_option("--clients", s->clients, "client identity names")->delimiter(',');
  init->callback([s, action] {
    *action = [s] {
      server::SecurityInitOptions o;
      o.clients = s->clients;
      Status st = server::security_init(s->dir, o);
      if (!st.ok()) return report_failure("security init", st);
      std::printf("%s: ca.pem, server.pem/.key, %zu client identities, governance.p7s, permissions.p7s\n",
                  s->dir.c_str(), s->clients.size());
      return static_cast<int>(kExitOk);
    };
  });
}

}  // namespace rold::tools
