// Fixtures for the server tests: a private DDS domain and partition per test process, tiny
// checkpoints written by the trainer, and a service running on its own thread.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "rold/server/client.h"
#include "rold/server/service.h"
#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/checkpoint_dir.h"

extern char** environ;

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

inline trainer::ModelConfig tiny_config(trainer::ModelKind kind = trainer::ModelKind::kAta) {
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

// <root>/<run>/step-<step>/{model.safetensors,state.json} (a checkpoint that passes the
// checks, val_loss 0.25); returns the checkpoint id.
inline std::string make_checkpoint(const std::string& root, const std::string& run, int64_t step, uint64_t seed,
                                   const trainer::ModelConfig& cfg = tiny_config()) {
  const std::string name = trainer::checkpoint_name(step);
  fs::path dir = fs::path(root) / run / name;
  fs::create_directories(dir);
  auto model = trainer::Model<float>::create(cfg, seed);
  EXPECT_TRUE(model.ok()) << model.status().to_string();
  EXPECT_TRUE(trainer::save_model((dir / trainer::kModelFile).string(), *model.value()).ok());
  Status st =
      trainer::write_checkpoint_state(dir.string(), {{"step", step}, {"val_loss", 0.25}}, {trainer::kModelFile});
  EXPECT_TRUE(st.ok()) << st.to_string();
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

// Serves the checkpoints under ckpt_dir (and latents of the shard sets under shards_dir, when
// given).
inline ServiceOptions server_options(const std::string& ckpt_dir, const DdsOptions& dds,
                                     const std::string& shards_dir = "") {
  ServiceOptions o;
  o.checkpoints_dir = ckpt_dir;
  o.shards_dir = shards_dir;
  o.dds = dds;
  o.rescan_ms = 200;
  o.log = false;
  o.rival_check_ms = 0;  // the partition is the test's own; ServeProcess tests keep the check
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

// ---- programs as child processes --------------------------------------------------------

inline std::string rold_binary() {
  const char* b = std::getenv("ROLD_BINARY");
  return b ? b : "";
}

// Starts argv[0] with stdout to out_path and stderr to err_path (default: out_path too); -1
// when it cannot.
inline pid_t spawn(const std::vector<std::string>& argv, const std::string& out_path,
                   const std::string& err_path = "") {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (err_path.empty())
    posix_spawn_file_actions_adddup2(&fa, 1, 2);
  else
    posix_spawn_file_actions_addopen(&fa, 2, err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  pid_t pid = -1;
  int rc = posix_spawn(&pid, args[0], &fa, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  return rc == 0 ? pid : -1;
}

// Exit status of pid, or -1 if it did not end within timeout_ms (then it is killed).
inline int wait_exit(pid_t pid, int timeout_ms) {
  auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  while (std::chrono::steady_clock::now() < deadline) {
    int st = 0;
    if (waitpid(pid, &st, WNOHANG) == pid) return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return -1;
}

inline int run_to_end(const std::vector<std::string>& argv, const std::string& out, int timeout_ms,
                      const std::string& err = "") {
  pid_t pid = spawn(argv, out, err);
  return pid < 0 ? -2 : wait_exit(pid, timeout_ms);
}

// `rold serve ARGS...` as a child process logging to a file; killed on destruction if it still
// runs, so that a failed ASSERT never leaves a server behind.
class ServeProcess {
 public:
  ServeProcess(const std::vector<std::string>& args, std::string log) : log_(std::move(log)) {
    std::vector<std::string> argv = {rold_binary(), "serve"};
    argv.insert(argv.end(), args.begin(), args.end());
    pid_ = spawn(argv, log_);
    EXPECT_GT(pid_, 0) << "cannot start " << argv[0];
  }
  // `rold serve ARGS... --domain D --partition P` on dds's domain and partition.
  ServeProcess(const DdsOptions& dds, std::vector<std::string> args, std::string log)
      : ServeProcess(with_dds(std::move(args), dds), std::move(log)) {}
  ~ServeProcess() {
    if (pid_ > 0) wait_exit(pid_, 0);
  }
  ServeProcess(const ServeProcess&) = delete;
  ServeProcess& operator=(const ServeProcess&) = delete;

  pid_t pid() const { return pid_; }
  std::string log() const {
    auto text = shards::read_file(log_);
    return text.ok() ? text.value() : "";
  }
  // True once the log holds `text` (e.g. "serving": start() is done); false when the process
  // ended or timeout_ms passed first.
  bool wait_for_log(const std::string& text, int timeout_ms = 20000) {
    for (auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
         std::chrono::steady_clock::now() < end; std::this_thread::sleep_for(std::chrono::milliseconds(20))) {
      if (log().find(text) != std::string::npos) return true;
      if (exited()) return false;
    }
    return false;
  }
  // Whether it has ended (then exit_code() says how).
  bool exited() {
    if (pid_ <= 0) return true;
    int st = 0;
    if (waitpid(pid_, &st, WNOHANG) != pid_) return false;
    code_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
    pid_ = -1;
    return true;
  }
  // Waits up to timeout_ms for it to end by itself; -1 if it did not (then it is killed).
  int exit_code(int timeout_ms) {
    if (pid_ > 0) {
      code_ = wait_exit(pid_, timeout_ms);
      pid_ = -1;
    }
    return code_;
  }
  // SIGTERM, then its exit status (-1: it did not end within timeout_ms and was killed).
  int stop(int timeout_ms = 10000) {
    if (pid_ > 0) kill(pid_, SIGTERM);
    return exit_code(timeout_ms);
  }

 private:
  static std::vector<std::string> with_dds(std::vector<std::string> args, const DdsOptions& dds) {
    args.insert(args.end(), {"--domain", std::to_string(dds.domain_id), "--partition", dds.partition});
    return args;
  }
  std::string log_;
  pid_t pid_ = -1;
  int code_ = -1;
};

// Runs tests/server/independent's participant (plain C, PROTOCOL.md only) against the domain and
// partition of dds with extra flags (--security, --checkpoint, --timeout-ms); its JSON result,
// or null (with a test failure) when it did not run to the end.
inline nlohmann::json run_independent(const DdsOptions& dds, const std::vector<std::string>& flags,
                                      const std::string& out, int timeout_ms = 30000) {
  std::vector<std::string> argv = {ROLD_INDEPENDENT_PARTICIPANT, std::to_string(dds.domain_id), dds.partition};
  argv.insert(argv.end(), flags.begin(), flags.end());
  int rc = run_to_end(argv, out, timeout_ms, out + ".stderr");
  auto text = shards::read_file(out);
  auto err = shards::read_file(out + ".stderr");
  EXPECT_EQ(rc, 0) << (text.ok() ? text.value() : "") << (err.ok() ? err.value() : "");
  if (rc != 0 || !text.ok()) return nullptr;
  auto j = nlohmann::json::parse(text.value(), nullptr, false);
  EXPECT_FALSE(j.is_discarded()) << text.value();
  return j.is_discarded() ? nullptr : j;
}

}  // namespace rold::server::testing
