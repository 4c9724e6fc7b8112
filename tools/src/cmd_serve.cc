// `rold serve`: the DDS service (server/PROTOCOL.md); `rold query checkpoints|fetch|status`,
// `rold encode`, `rold latents`, `rold act`: its clients; `rold security init`: the CA,
// identities and signed documents for DDS Security. Thin over rold_server.
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <memory>
#include <random>
#include <thread>

#include <yaml-cpp/yaml.h>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "rold/server/client.h"
#include "rold/server/security.h"
#include "rold/server/service.h"
#include "rold/shards/clock.h"
#include "rold/shards/file_io.h"
#include "rold/shards/yaml_tree.h"
#include "rold/trainer/data.h"
#include "rold/trainer/models.h"
#include "rold/trainer/policy.h"
#include "rold/tsne/latents_csv.h"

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

// A command's exit code, after the process's DDS entities are gone (server::shutdown_dds).
int and_shutdown_dds(int rc) {
  server::shutdown_dds();
  return rc;
}

// ---- serve --------------------------------------------------------------------------------

struct ServeFlags {
  server::ServiceOptions options;
  DdsFlags dds;
  std::string config;
};

// YAML: domain, partition, workers, queue_capacity, max_inflight_per_client, max_request_mib,
// rescan_ms, max_cached_models, loopback_only, cyclone_xml (docs/server.md). Flags given on the
// command line win over the file.
Status apply_config(const std::string& path, ServeFlags* f, CLI::App* app) {
  YAML::Node y;
  try {
    y = YAML::LoadFile(path);
  } catch (const std::exception& e) {
    return invalid_argument("config " + path + ": " + e.what());
  }
  if (Status t = shards::check_yaml_tree(y); !t.ok()) return invalid_argument("config " + path + ": " + t.message());
  if (!y.IsMap()) return invalid_argument("config " + path + ": expected a mapping");
  static const char* known[] = {
      "domain",    "partition",         "workers",       "queue_capacity", "max_inflight_per_client",
      "rescan_ms", "max_cached_models", "loopback_only", "cyclone_xml",    "status",
      "shards",    "max_request_mib"};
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
    if (y["max_request_mib"] && app->count("--max-request-mib") == 0)
      o.max_request_bytes = y["max_request_mib"].as<size_t>() << 20;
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
  StopSignals signals;
  server::Service service(f.options);
  Status st = service.start();
  if (!st.ok()) return report_failure("serve", st);
  std::atomic<bool> done{false};
  std::thread waiter([&] {
    while (!done) {
      if (signals.signal() != 0) {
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
  std::fprintf(stderr, "rold serve: exit after %s\n", signals.signal_name());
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

int run_query_checkpoints(const QueryFlags& f) {
  auto c = connect(f);
  if (!c.ok()) return report_failure("query checkpoints", c.status());
  auto list = c.value()->checkpoints();
  if (!list.ok()) return report_failure("query checkpoints", list.status());
  std::printf("%-40s %-11s %-7s %10s %10s %12s  %-20s %s\n", "id", "kind", "preset", "step", "val_loss", "bytes",
              "created", "sha256");
  for (const auto& m : list.value()) {
    std::string loss = std::isnan(m.val_loss) ? "-" : std::to_string(m.val_loss);
    std::printf("%-40s %-11s %-7s %10lld %10s %12llu  %-20s %s\n", m.id.c_str(), trainer::model_kind_name(m.model_kind),
                m.preset.c_str(), static_cast<long long>(m.step), loss.c_str(), static_cast<unsigned long long>(m.size),
                shards::utc_iso8601(m.created_unix_ms / 1000).c_str(), m.sha256.substr(0, 16).c_str());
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
    std::printf("%s: %llu bytes, %u chunks received (resumed from chunk %u), sha256 verified, %.1f MB/s\n", out.c_str(),
                static_cast<unsigned long long>(r.value().bytes), r.value().chunks_received, r.value().resumed_from,
                r.value().bytes / 1e6 / std::max(s, 1e-6));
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
              shards::utc_iso8601(s.value().updated_unix_ms / 1000).c_str(), s.value().json.c_str());
  return kExitOk;
}

// ---- encode, latents, act ------------------------------------------------------------------

struct ClientFlags {
  DdsFlags dds;
  int64_t timeout_ms = 10000;
  std::string checkpoint, shards, out, input, sampler = "ddim";
  std::vector<std::string> subsets;
  std::vector<uint64_t> episodes;
  uint32_t n = 256, steps = 50, batch = 256;
  uint64_t seed = 1;
  bool seed_given = false, random = false, state = false;
  int horizon = 0, n_img = 0, feature_dim = 0, state_dim = -1, lang_dim = 0;
};

Result<std::unique_ptr<server::Client>> connect(const ClientFlags& f) {
  server::ClientOptions co;
  co.dds = dds_options(f.dds);
  co.timeout_ms = f.timeout_ms;
  return server::Client::connect(co);
}

// The checkpoint's preset configuration from the catalog: the default shapes when the
// command line does not give them (a run's data may have changed F, T or h: the server's
// error message then names the sizes it expects).
Result<trainer::ModelConfig> catalog_config(server::Client& c, const std::string& id) {
  ROLD_ASSIGN_OR_RETURN(auto list, c.checkpoints());
  for (const auto& m : list)
    if (m.id == id) {
      auto cfg = trainer::ModelConfig::preset_config(m.preset == "custom" ? "tiny" : m.preset, m.model_kind);
      if (!cfg.ok())
        return invalid_argument("checkpoint '" + id + "' has kind '" + trainer::model_kind_name(m.model_kind) +
                                "': " + cfg.status().message());
      return cfg;
    }
  return not_found("checkpoint '" + id + "' is not in the catalog");
}

Status write_output(const std::string& path, const std::string& text) {
  if (path.empty() || path == "-") {
    std::fwrite(text.data(), 1, text.size(), stdout);
    return Status::ok_status();
  }
  return shards::write_file_atomic(path, text);
}

// Windows read here from a local shard set, encoded by the server (EncodeRequest).
int run_encode(const ClientFlags& f) {
  auto c = connect(f);
  if (!c.ok()) return report_failure("encode", c.status());
  auto cfg = catalog_config(*c.value(), f.checkpoint);
  if (!cfg.ok()) return report_failure("encode", cfg.status());
  trainer::WindowOptions wo;
  wo.shards = {f.shards};
  wo.horizon = f.horizon > 0 ? f.horizon : cfg.value().h;
  wo.subsets = f.subsets;
  wo.val_fraction = 0;
  wo.use_state = f.state;
  wo.seed = f.seed;
  auto sampler = trainer::WindowSampler::open(wo);
  if (!sampler.ok()) return report_failure("encode", sampler.status());
  tsne::LatentsTable table;
  auto t0 = std::chrono::steady_clock::now();
  for (uint32_t done = 0; done < f.n;) {
    const int B = static_cast<int>(std::min(f.batch, f.n - done));
    trainer::Batch b;
    Status st = sampler.value()->next(B, &b);
    if (!st.ok()) return report_failure("encode", st);
    server::EncodeInput in;
    in.batch = static_cast<uint32_t>(B);
    in.actions = b.actions;
    in.mask = b.mask;
    in.img = b.img;
    in.state = b.state;
    in.lang = b.lang;
    auto r = c.value()->encode(f.checkpoint, in);
    if (!r.ok()) return report_failure("encode", r.status());
    std::vector<server::LatentLabelView> labels(B);
    for (int i = 0; i < B; ++i) {
      labels[i].subset = sampler.value()->subsets()[b.subset[i]].name;
      labels[i].episode = b.episode[i];
      labels[i].step = static_cast<uint32_t>(b.start[i]);
      labels[i].instruction = b.instruction[i];
      labels[i].skill = b.skill[i];
    }
    add_latent_rows(&table, labels, r.value().mean, r.value().dz);
    done += B;
  }
  double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  Status st = write_output(f.out, tsne::format_latents_csv(table));
  if (!st.ok()) return report_failure("encode", st);
  std::fprintf(stderr, "rold encode: %zu windows of %s encoded by %s in %.2f s (dz %zu)%s%s\n", table.rows(),
               f.shards.c_str(), f.checkpoint.c_str(), s, table.dim, f.out.empty() ? "" : " -> ", f.out.c_str());
  return kExitOk;
}

// Windows sampled and encoded by the server from a shard set under its --shards root.
int run_latents(const ClientFlags& f) {
  auto c = connect(f);
  if (!c.ok()) return report_failure("latents", c.status());
  server::LatentsQuery q;
  q.shard_set = f.shards;
  q.subsets = f.subsets;
  q.n = f.n == 0 && f.episodes.empty() ? 256 : f.n;
  q.episodes = f.episodes;
  q.seed = f.seed;
  tsne::LatentsTable table;
  auto t0 = std::chrono::steady_clock::now();
  auto rid = c.value()->send_latents(f.checkpoint, q);
  if (!rid.ok()) return report_failure("latents", rid.status());
  Status st = c.value()->receive_latents(rid.value(), [&](const server::LatentsBatchView& b) {
    add_latent_rows(&table, b.labels, b.z, b.dz);
    return Status::ok_status();
  });
  if (!st.ok()) return report_failure("latents", st);
  double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  st = write_output(f.out, tsne::format_latents_csv(table));
  if (!st.ok()) return report_failure("latents", st);
  std::fprintf(stderr, "rold latents: %zu latents (dz %zu) of shard set '%s' in %.2f s (%.0f/s)%s%s\n", table.rows(),
               table.dim, f.shards.c_str(), s, table.rows() / std::max(s, 1e-9), f.out.empty() ? "" : " -> ",
               f.out.c_str());
  return kExitOk;
}

// A JSON number array, nested to any depth, flattened row-major.
Status flatten(const nlohmann::json& j, const std::string& key, std::vector<float>* out) {
  if (j.is_number()) {
    out->push_back(j.get<float>());
    return Status::ok_status();
  }
  if (!j.is_array()) return invalid_argument(key + ": expected numbers or arrays of numbers");
  for (const auto& v : j) ROLD_RETURN_IF_ERROR(flatten(v, key, out));
  return Status::ok_status();
}

Status read_observation(const std::string& path, server::ActInput* in) {
  ROLD_ASSIGN_OR_RETURN(std::string text, shards::read_file(path));
  auto j = nlohmann::json::parse(text, nullptr, false);
  if (!j.is_object()) return invalid_argument(path + ": expected a JSON object {\"img\", \"state\", \"lang\"}");
  for (const auto& [k, v] : j.items()) {
    if (k == "img")
      ROLD_RETURN_IF_ERROR(flatten(v, path + ": img", &in->img));
    else if (k == "state")
      ROLD_RETURN_IF_ERROR(flatten(v, path + ": state", &in->state));
    else if (k == "lang")
      ROLD_RETURN_IF_ERROR(flatten(v, path + ": lang", &in->lang));
    else
      return invalid_argument(path + ": unknown key '" + k + "' (img, state, lang)");
  }
  return Status::ok_status();
}

int run_act(const ClientFlags& f) {
  if (f.random == !f.input.empty())
    return report_failure("act", invalid_argument("give exactly one of --input obs.json and --random"));
  auto c = connect(f);
  if (!c.ok()) return report_failure("act", c.status());
  server::ActInput in;
  in.sampler = f.sampler;
  in.steps = f.steps;
  in.has_seed = f.seed_given;
  in.seed = f.seed;
  if (f.random) {
    auto cfg = catalog_config(*c.value(), f.checkpoint);
    if (!cfg.ok()) return report_failure("act", cfg.status());
    const int n_img = f.n_img > 0 ? f.n_img : cfg.value().n_img, F = f.feature_dim > 0 ? f.feature_dim : cfg.value().F;
    const int S = f.state_dim >= 0 ? f.state_dim : cfg.value().S, T = f.lang_dim > 0 ? f.lang_dim : cfg.value().T;
    std::mt19937_64 gen(f.seed);
    std::normal_distribution<float> normal;
    if (!cfg.value().obs_agnostic) {
      in.img.resize(size_t(n_img) * F);
      for (auto& v : in.img) v = normal(gen);
      in.state.resize(size_t(S));
      for (auto& v : in.state) v = normal(gen);
    }
    in.lang.assign(size_t(std::max(T, 0)), 0.f);
    if (!in.lang.empty()) in.lang[0] = 1.f;  // a one-hot stand-in for an instruction embedding
  } else {
    Status st = read_observation(f.input, &in);
    if (!st.ok()) return report_failure("act", st);
  }
  auto t0 = std::chrono::steady_clock::now();
  auto r = c.value()->act(f.checkpoint, in);
  if (!r.ok()) return report_failure("act", r.status());
  double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  nlohmann::json head = {{"checkpoint", f.checkpoint},
                         {"sampler", f.sampler},
                         {"h", r.value().h},
                         {"a", r.value().a},
                         {"round_trip_ms", ms}};
  if (f.sampler == "ddim" || f.sampler == "dpm2m") head["steps"] = f.steps;
  if (f.seed_given) head["seed"] = f.seed;
  // One action per line: the header fields, then "actions": [[A floats], ...].
  std::string text = head.dump();
  text.pop_back();
  text += ",\n \"actions\": [\n";
  for (uint32_t t = 0; t < r.value().h; ++t) {
    nlohmann::json row = nlohmann::json::array();
    for (uint32_t d = 0; d < r.value().a; ++d) row.push_back(r.value().actions[size_t(t) * r.value().a + d]);
    text += "  " + row.dump() + (t + 1 < r.value().h ? ",\n" : "\n");
  }
  text += " ]}\n";
  Status st = write_output(f.out, text);
  if (!st.ok()) return report_failure("act", st);
  return kExitOk;
}

// ---- security -----------------------------------------------------------------------------

struct SecurityFlags {
  std::string dir, name;
  server::SecurityInitOptions init;
};

}  // namespace

void add_latent_rows(tsne::LatentsTable* t, const std::vector<server::LatentLabelView>& labels,
                     const std::vector<float>& z, uint32_t dz) {
  t->dim = dz;
  for (const auto& l : labels) {
    t->subset.push_back(l.subset);
    t->episode.push_back(l.episode);
    t->step.push_back(l.step);
    t->skill.push_back(l.skill);
    t->instruction.push_back(l.instruction);
  }
  t->z.insert(t->z.end(), z.begin(), z.end());
}

void add_serve_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<ServeFlags>();
  CLI::App* serve =
      root.add_subcommand("serve", "serve checkpoints and training status over DDS (loopback only by default)");
  serve
      ->add_option("--checkpoints", f->options.checkpoints_dir,
                   "directory of checkpoints (*/model.safetensors + state.json)")
      ->required();
  serve->add_option("--status", f->options.status_file, "training status JSON file to relay");
  serve->add_option("--shards", f->options.shards_dir, "root of shard sets for latents queries");
  serve->add_option("--config", f->config, "YAML service configuration (docs/server.md)");
  serve->add_option("--workers", f->options.workers, "worker threads")->check(CLI::Range(1, 64));
  serve->add_option("--max-inflight", f->options.max_inflight_per_client, "in-flight requests per client")
      ->check(CLI::Range(1, 1024));
  serve
      ->add_option_function<size_t>(
          "--max-request-mib", [f](size_t mib) { f->options.max_request_bytes = mib << 20; },
          "requests larger than this are dropped by DDS on arrival (default 16)")
      ->check(CLI::Range(1, 2047));
  serve->add_flag(
      "--quiet", [f](int64_t) { f->options.log = false; }, "no event lines on stderr");
  add_dds_flags(serve, &f->dds, "server");
  serve->callback([f, serve, action] { *action = [f, serve] { return and_shutdown_dds(run_serve(*f, serve)); }; });

  auto q = std::make_shared<QueryFlags>();
  CLI::App* query = root.add_subcommand("query", "ask a running `rold serve`");
  query->require_subcommand(1);
  auto common = [&](CLI::App* a) {
    add_dds_flags(a, &q->dds, "client1");
    a->add_option("--timeout-ms", q->timeout_ms, "wait this long for the server and each reply");
  };
  CLI::App* list = query->add_subcommand("checkpoints", "list the checkpoint catalog");
  common(list);
  list->callback([q, action] { *action = [q] { return and_shutdown_dds(run_query_checkpoints(*q)); }; });
  CLI::App* fetch = query->add_subcommand("fetch", "fetch a checkpoint's file (resumable, checksummed)");
  fetch->add_option("id", q->id, "checkpoint id")->required();
  fetch->add_option("--out", q->out, "output directory");
  fetch->add_option("--file", q->file, "model.safetensors or state.json");
  fetch->add_flag("--all", q->all_files, "both files");
  common(fetch);
  fetch->callback([q, action] { *action = [q] { return and_shutdown_dds(run_query_fetch(*q)); }; });
  CLI::App* status = query->add_subcommand("status", "the relayed training status");
  common(status);
  status->callback([q, action] { *action = [q] { return and_shutdown_dds(run_query_status(*q)); }; });

  auto client_common = [](CLI::App* a, ClientFlags* f) {
    add_dds_flags(a, &f->dds, "client1");
    a->add_option("--timeout-ms", f->timeout_ms, "wait this long for the server and each reply");
    a->add_option("--checkpoint", f->checkpoint, "checkpoint id (rold query checkpoints)")->required();
  };
  auto e = std::make_shared<ClientFlags>();
  CLI::App* encode =
      root.add_subcommand("encode", "encode windows of a local shard set with a served checkpoint (latents.csv)");
  client_common(encode, e.get());
  encode->add_option("--shards", e->shards, "shard set directory (read here)")->required();
  encode->add_option("--subsets", e->subsets, "subsets (default: all not excluded)")->delimiter(',');
  encode->add_option("--n", e->n, "windows")->check(CLI::Range(1u, 1u << 24));
  encode->add_option("--batch", e->batch, "windows per request")->check(CLI::Range(1, 1024));
  encode->add_option("--seed", e->seed, "window sampler seed");
  encode->add_option("--horizon", e->horizon, "window length h (default: the checkpoint preset's)");
  encode->add_flag("--state", e->state, "send the low-dim state (fine-tuned models)");
  encode->add_option("--out", e->out, "latents.csv (default: stdout)");
  encode->callback([e, action] { *action = [e] { return and_shutdown_dds(run_encode(*e)); }; });

  auto l = std::make_shared<ClientFlags>();
  CLI::App* lat = root.add_subcommand(
      "latents", "stream the latents of a shard set under the server's --shards (latents.csv for rold tsne)");
  client_common(lat, l.get());
  lat->add_option("--shards", l->shards, "shard set, relative to the server's --shards root")->required();
  lat->add_option("--subsets", l->subsets, "subsets (default: all not excluded)")->delimiter(',');
  l->n = 0;
  lat->add_option("--n", l->n, "latents (default 256; not with --episodes)")->check(CLI::Range(1u, 1u << 20));
  lat->add_option("--episodes", l->episodes, "every window of these episode indices of each subset")->delimiter(',');
  lat->add_option("--seed", l->seed, "window sampler seed");
  lat->add_option("--out", l->out, "latents.csv (default: stdout)");
  lat->callback([l, action] { *action = [l] { return and_shutdown_dds(run_latents(*l)); }; });

  auto a = std::make_shared<ClientFlags>();
  CLI::App* act = root.add_subcommand("act", "one action chunk for an observation from a served policy (JSON)");
  client_common(act, a.get());
  act->add_option("--input", a->input, "observation JSON {\"img\": [n_img][F], \"state\": [S], \"lang\": [T]}");
  act->add_flag("--random", a->random, "a random observation of the checkpoint preset's shapes");
  act->add_option("--sampler", a->sampler, "ddpm, ddim, ode or dpm2m")
      ->check(CLI::IsMember(
          std::vector<std::string>(std::begin(trainer::kSamplerNames), std::end(trainer::kSamplerNames))));
  act->add_option("--steps", a->steps, "steps of ddim or dpm2m")->check(CLI::Range(1, 1000));
  act->add_option_function<uint64_t>(
      "--seed",
      [a](uint64_t v) {
        a->seed = v;
        a->seed_given = true;
      },
      "initial noise seed (default: the server draws one)");
  act->add_option("--n-img", a->n_img, "--random: image tokens (default: preset)");
  act->add_option("--feature-dim", a->feature_dim, "--random: F (default: preset)");
  act->add_option("--state-dim", a->state_dim, "--random: S (default: preset)");
  act->add_option("--lang-dim", a->lang_dim, "--random: T (default: preset)");
  act->add_option("--out", a->out, "chunk JSON (default: stdout)");
  act->callback([a, action] { *action = [a] { return and_shutdown_dds(run_act(*a)); }; });

  auto s = std::make_shared<SecurityFlags>();
  CLI::App* sec = root.add_subcommand("security", "DDS Security material");
  sec->require_subcommand(1);
  CLI::App* init = sec->add_subcommand("init", "create a CA, identities and signed governance/permissions");
  init->add_option("dir", s->dir, "output directory (new or empty)")->required();
  init->add_option("--clients", s->init.clients, "client identity names")->delimiter(',');
  init->add_option("--partition", s->init.partition,
                   "the partition `rold serve --partition` will serve: each client's grants are "
                   "PARTITION (catalog, status) and PARTITION.id.<client> (its requests and replies)");
  init->add_option("--days", s->init.days, "validity of the certificates and grants, from now")
      ->check(CLI::PositiveNumber);
  init->callback([s, action] {
    *action = [s] {
      Status st = server::security_init(s->dir, s->init);
      if (!st.ok()) return report_failure("security init", st);
      std::printf("%s: ca.pem, server.pem/.key, %zu client identities, governance.p7s, permissions.p7s "
                  "(partition '%s', %d days)\n",
                  s->dir.c_str(), s->init.clients.size(), s->init.partition.c_str(), s->init.days);
      return static_cast<int>(kExitOk);
    };
  });
  CLI::App* revoke = sec->add_subcommand(
      "revoke", "add an identity's certificate to DIR/crl.pem; servers started afterwards refuse it");
  revoke->add_option("dir", s->dir, "directory made by `rold security init`")->required();
  revoke->add_option("name", s->name, "identity to revoke")->required();
  revoke->callback([s, action] {
    *action = [s] {
      Status st = server::security_revoke(s->dir, s->name);
      if (!st.ok()) return report_failure("security revoke", st);
      std::printf("%s: %s revoked in crl.pem (restart the server to apply)\n", s->dir.c_str(), s->name.c_str());
      return static_cast<int>(kExitOk);
    };
  });
}

}  // namespace rold::tools
