// Fixtures for the server tests: a private DDS domain and partition per test process, tiny
// checkpoints written by the trainer, and a service running on its own thread.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <string>
#include <thread>

#include <gtest/gtest.h>

#include "rold/server/client.h"
#include "rold/server/service.h"
#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"

namespace rold::server::testing {

namespace fs = std::filesystem;

// Domain ids 100..219 (ports stay below 65535), one per test process; partition per process
// and per test so that concurrent runs of other engineers never see our traffic.
inline DdsOptions test_dds(const std::string& tag) {
  DdsOptions o;
  o.domain_id = 100 + static_cast<uint32_t>(getpid() % 120);
  o.partition = "rold-test-" + std::to_string(getpid()) + "-" + tag;
  return o;
}

inline trainer::ModelConfig tiny_config(const std::string& kind = "ata") {
  auto cfg = trainer::ModelConfig::preset_config("tiny", kind).value();
  cfg.d = 32;
  cfg.heads = 2;
  cfg.enc_layers = cfg.cond_layers = 1;
  cfg.dec_layers = cfg.den_layers = 1;
  cfg.dz = 8;
  cfg.h = 4;
  cfg.F = 16;
  cfg.T = 8;
  return cfg;
}

// <root>/<run>/step-<step>/{model.safetensors,state.json}; returns the checkpoint id.
inline std::string make_checkpoint(const std::string& root, const std::string& run, int64_t step,
                                   uint64_t seed, const trainer::ModelConfig& cfg = tiny_config()) {
  char name[32];
  std::snprintf(name, sizeof name, "step-%07lld", static_cast<long long>(step));
  fs::path dir = fs::path(root) / run / name;
  fs::create_directories(dir);
  auto model = trainer::Model<float>::create(cfg, seed);
  EXPECT_TRUE(model.ok()) << model.status().to_string();
  EXPECT_TRUE(trainer::save_model((dir / "model.safetensors").string(), *model.value()).ok());
  std::string state = "{\"step\": " + std::to_string(step) + ", \"val_loss\": 0.25}";
  EXPECT_TRUE(shards::write_file_atomic((dir / "state.json").string(), state).ok());
  return run + "/" + name;
}

inline std::string temp_dir(const std::string& tag) {
  fs::path p = fs::temp_directory_path() / ("rold-server-" + tag + "-" + std::to_string(getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

// A Service running its WaitSet loop on a thread; stopped and joined on destruction.
class ServerThread {
 public:
  explicit ServerThread(ServiceOptions o) : service_(std::move(o)) {
    Status st = service_.start();
    EXPECT_TRUE(st.ok()) << st.to_string();
    if (st.ok()) thread_ = std::thread([this] { run_status_ = service_.run(); });
  }
  ~ServerThread() { stop(); }
  void stop() {
    service_.stop();
    if (thread_.joinable()) thread_.join();
  }
  Service& service() { return service_; }

 private:
  Service service_;
  std::thread thread_;
  Status run_status_;
};

inline ServiceOptions server_options(const std::string& ckpt_dir, const DdsOptions& dds) {
  ServiceOptions o;
  o.checkpoints_dir = ckpt_dir;
  o.dds = dds;
  o.rescan_ms = 200;
  o.log = false;
  return o;
}

inline std::unique_ptr<Client> connect_client(const DdsOptions& dds, const std::string& id,
                                              int64_t timeout_ms = 10000) {
  ClientOptions co;
  co.dds = dds;
  co.client_id = id;
  co.timeout_ms = timeout_ms;
  auto c = Client::connect(co);
  EXPECT_TRUE(c.ok()) << c.status().to_string();
  return c.ok() ? std::move(c).value() : nullptr;
}

}  // namespace rold::server::testing
