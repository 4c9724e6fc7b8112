#include "rold/shards/dir_lock.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "testing.h"

namespace rold::shards {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

TEST(DirLock, WritesItsHolderAndRemovesTheFileOnRelease) {
  testing::ScratchDir dir;
  auto lock = DirLock::acquire(dir.path(), "rold test");
  ASSERT_TRUE(lock.ok()) << lock.status().to_string();
  EXPECT_TRUE(lock->held());
  EXPECT_EQ(lock->path(), dir / ".rold.lock");
  json j = json::parse(testing::slurp(dir / ".rold.lock"));
  EXPECT_EQ(j["pid"], ::getpid());
  EXPECT_EQ(j["command"], "rold test");
  EXPECT_FALSE(j["host"].get<std::string>().empty());
  EXPECT_EQ(j["started_at"].get<std::string>().size(), 20u);  // 2026-12-24T21:40:00Z
  EXPECT_EQ(lock->stale().pid, 0);
  EXPECT_EQ(lock->takeover_message(), "");
  lock->release();
  EXPECT_FALSE(lock->held());
  EXPECT_FALSE(fs::exists(dir / ".rold.lock")) << "a released directory lists as before";
  lock->release();  // idempotent
}

TEST(DirLock, SecondOpenInTheSameProcessIsRefusedWithThePidAndLeavesTheFile) {
  testing::ScratchDir dir;
  auto first = DirLock::acquire(dir.path(), "rold train");
  ASSERT_TRUE(first.ok()) << first.status().to_string();
  const std::string before = testing::slurp(dir / ".rold.lock");
  auto second = DirLock::acquire(dir.path(), "rold train");
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), StatusCode::kAlreadyExists);
  const std::string& m = second.status().message();
  const std::string pid = std::to_string(::getpid());
  EXPECT_EQ(m.rfind(dir.path() + " is in use: another rold train (pid " + pid + ", started ", 0), 0u) << m;
  EXPECT_NE(m.find("holds " + dir.path() + "/.rold.lock; wait for it to finish, or stop it (kill " + pid),
            std::string::npos)
      << m;
  EXPECT_EQ(testing::slurp(dir / ".rold.lock"), before) << "the refusal leaves the holder's file as it was";
  // The moved lock still holds; released, the directory is free again.
  DirLock moved = std::move(first.value());
  EXPECT_TRUE(moved.held());
  EXPECT_FALSE(DirLock::acquire(dir.path(), "rold train").ok());
  moved.release();
  EXPECT_TRUE(DirLock::acquire(dir.path(), "rold train").ok());
}

TEST(DirLock, AChildHoldsItUntilKilledThenTheStaleLockIsTakenOver) {
  testing::ScratchDir dir;
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {  // holds the lock until SIGKILL: never releases it
    auto l = DirLock::acquire(dir.path(), "rold child");
    const char c = l.ok() ? 'y' : 'n';
    if (::write(ready[1], &c, 1) != 1) ::_exit(2);
    for (;;) ::pause();
  }
  struct KillOnExit {  // a failed assertion must not leave the child running
    pid_t pid;
    ~KillOnExit() {
      if (pid > 0 && ::kill(pid, SIGKILL) == 0) ::waitpid(pid, nullptr, 0);
    }
  } guard{child};
  ::close(ready[1]);
  char c = 0;
  ASSERT_EQ(::read(ready[0], &c, 1), 1);
  ::close(ready[0]);
  ASSERT_EQ(c, 'y');
  auto refused = DirLock::acquire(dir.path(), "rold parent");
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.status().message().find("another rold child (pid " + std::to_string(child) + ","),
            std::string::npos)
      << refused.status().message();

  ASSERT_EQ(::kill(child, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  guard.pid = 0;
  ASSERT_TRUE(WIFSIGNALED(status));
  ASSERT_TRUE(fs::exists(dir / ".rold.lock")) << "a killed holder leaves its file";

  auto taken = DirLock::acquire(dir.path(), "rold parent");
  ASSERT_TRUE(taken.ok()) << taken.status().to_string();
  EXPECT_EQ(taken->stale().pid, child);
  EXPECT_EQ(taken->stale().command, "rold child");
  const std::string& m = taken->takeover_message();
  EXPECT_EQ(m.rfind("took over the stale lock " + dir.path() + "/.rold.lock of rold child (pid " +
                        std::to_string(child) + ", started ",
                    0),
            0u)
      << m;
  EXPECT_TRUE(m.ends_with("which ended without releasing it; pid " + std::to_string(child) + " is no longer running"))
      << m;
  EXPECT_EQ(json::parse(testing::slurp(dir / ".rold.lock"))["pid"], ::getpid()) << "the file names the new holder";
}

TEST(DirLock, AnUnreadableLeftoverFileIsTakenWithoutAName) {
  testing::ScratchDir dir;
  testing::spit(dir / ".rold.lock", "not json");
  auto lock = DirLock::acquire(dir.path(), "rold ingest");
  ASSERT_TRUE(lock.ok()) << lock.status().to_string();
  EXPECT_EQ(lock->stale().pid, 0);
  EXPECT_EQ(lock->takeover_message(), "");
  EXPECT_EQ(json::parse(testing::slurp(dir / ".rold.lock"))["command"], "rold ingest");
}

TEST(DirLock, AMissingDirectoryIsAnIoError) {
  testing::ScratchDir dir;
  auto lock = DirLock::acquire(dir / "nowhere", "rold train");
  ASSERT_FALSE(lock.ok());
  EXPECT_EQ(lock.status().code(), StatusCode::kIoError);
  EXPECT_EQ(lock.status().message(),
            "cannot open the lock file " + (dir / "nowhere") + "/.rold.lock: No such file or directory");
}

}  // namespace
}  // namespace rold::shards
