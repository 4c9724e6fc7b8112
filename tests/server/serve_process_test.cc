// `rold serve` as a real process: catalog over loopback to this process, SIGTERM -> the
// catalog instances are disposed and the process exits 0; `rold query` against it.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <chrono>
#include <cstdlib>

#include "server/server_testing.h"

extern char** environ;

namespace rold::server {
namespace {

using namespace testing;

std::string rold_binary() {
  const char* b = std::getenv("ROLD_BINARY");
  return b ? b : "";
}

pid_t spawn(const std::vector<std::string>& argv, const std::string& out_path) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  pid_t pid = -1;
  int rc = posix_spawn(&pid, args[0], &fa, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  return rc == 0 ? pid : -1;
}

// Exit status of pid, or -1 if it did not end within timeout_ms (then it is killed).
int wait_exit(pid_t pid, int timeout_ms) {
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

int run_to_end(const std::vector<std::string>& argv, const std::string& out, int timeout_ms) {
  pid_t pid = spawn(argv, out);
  return pid < 0 ? -2 : wait_exit(pid, timeout_ms);
}

TEST(ServeProcess, SigtermDisposesAndExitsZero) {
  ASSERT_FALSE(rold_binary().empty()) << "ROLD_BINARY not set";
  std::string root = temp_dir("proc");
  std::string id = make_checkpoint(root, "run", 77, 9);
  ASSERT_TRUE(shards::write_file_atomic(root + "/status.json", R"({"step": 77, "loss": 1.5, "phase": "ata"})").ok());
  DdsOptions dds = test_dds("proc");
  std::string log = root + "/serve.log";
  pid_t pid = spawn({rold_binary(), "serve", "--checkpoints", root, "--status", root + "/status.json",
                     "--domain", std::to_string(dds.domain_id), "--partition", dds.partition},
                    log);
  ASSERT_GT(pid, 0);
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
    EXPECT_EQ(run_to_end({rold_binary(), "query", "checkpoints", "--domain", dom, "--partition", dds.partition}, qout, 20000), 0);
    EXPECT_NE(shards::read_file(qout).value().find(id), std::string::npos);
    EXPECT_EQ(run_to_end({rold_binary(), "query", "fetch", id, "--all", "--out", root + "-got", "--domain", dom,
                          "--partition", dds.partition}, qout, 20000), 0) << shards::read_file(qout).value();
    EXPECT_EQ(shards::read_file(root + "-got/model.safetensors").value(),
              shards::read_file(root + "/" + id + "/model.safetensors").value());
    EXPECT_EQ(run_to_end({rold_binary(), "query", "status", "--domain", dom, "--partition", dds.partition}, qout, 20000), 0);
    EXPECT_NE(shards::read_file(qout).value().find("step 77"), std::string::npos);
    EXPECT_EQ(run_to_end({rold_binary(), "query", "fetch", "no/such", "--domain", dom, "--partition", dds.partition}, qout, 20000), 3)
        << "unknown checkpoint is a not_found (exit 3)";

    ASSERT_EQ(kill(pid, SIGTERM), 0);
    EXPECT_EQ(wait_exit(pid, 10000), 0) << shards::read_file(log).value();
    // The disposes reached us: the catalog is empty after the orderly shutdown.
    auto after = client->checkpoints(200);
    ASSERT_TRUE(after.ok());
    EXPECT_TRUE(after.value().empty()) << "catalog instance not disposed";
  }
  std::string text = shards::read_file(log).value();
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

}  // namespace
}  // namespace rold::server
