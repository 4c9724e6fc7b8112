// One writer per directory: an advisory lock that `rold train` holds on its run directory
// and `rold ingest` on its output for as long as they write there.
//
// The lock is flock(LOCK_EX | LOCK_NB) on `<dir>/.rold.lock`. The kernel drops it when the
// holder's last descriptor closes, which includes death by SIGKILL: a lock file left by a
// killed writer is free again and is simply taken over. The holder writes who it is into the
// file (pid, host, command, start time), so a refused writer can say who holds the
// directory; an orderly release removes the file, so a finished directory lists as before.
#pragma once

#include <cstdint>
#include <string>

#include "rold/shards/status.h"

namespace rold::shards {

// The lock file's name inside the locked directory (hidden: listings of checkpoints and
// shards skip it, and `rold shards verify` only looks at shard-like names).
inline constexpr const char* kDirLockName = ".rold.lock";

// Who holds, or held, a directory's lock: what the holder wrote into the lock file.
struct DirLockHolder {
  int64_t pid = 0;         // 0 when the file names nobody (yet)
  std::string host;        // gethostname() of the holder
  std::string command;     // e.g. "rold train"
  std::string started_at;  // UTC, ISO 8601 (clock.h)

  // "rold train (pid 1234, started 2026-12-24T21:40:00Z, on host X)".
  std::string describe() const;
};

class DirLock {
 public:
  DirLock() = default;  // holds nothing
  ~DirLock();           // release()
  DirLock(DirLock&& other) noexcept;
  DirLock& operator=(DirLock&& other) noexcept;
  DirLock(const DirLock&) = delete;
  DirLock& operator=(const DirLock&) = delete;

  // Takes the lock of the existing directory dir for `command` (who the refusal of another
  // writer names). Refused while another open lock file holds it, in this process or another,
  // with kAlreadyExists naming dir, the holder and what to do; the holder's file is untouched.
  static Result<DirLock> acquire(const std::string& dir, const std::string& command);

  bool held() const { return fd_ >= 0; }
  const std::string& path() const { return path_; }  // <dir>/.rold.lock
  // The holder named by a lock file left behind by a writer that died holding it (pid 0 when
  // the lock was not taken over), and a sentence for the log about it ("" when none).
  const DirLockHolder& stale() const { return stale_; }
  const std::string& takeover_message() const { return takeover_; }

  // Removes the lock file (while still holding it) and drops the lock; idempotent.
  void release();

 private:
  int fd_ = -1;
  std::string path_;
  DirLockHolder stale_;
  std::string takeover_;
};

}  // namespace rold::shards
