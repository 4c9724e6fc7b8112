#include "rold/shards/dir_lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstring>
#include <thread>
#include <utility>

#include <nlohmann/json.hpp>

#include "rold/shards/clock.h"

namespace rold::shards {
namespace {

using nlohmann::json;

std::string errno_text(int e) {
  return std::strerror(e);
}

std::string this_host() {
  char b[256] = {};
  if (::gethostname(b, sizeof b - 1) != 0) return "";
  return b;
}

// The whole file from offset 0 (a lock file is a few hundred bytes).
std::string read_all(int fd) {
  std::string out;
  char b[512];
  for (off_t at = 0;;) {
    const ssize_t n = ::pread(fd, b, sizeof b, at);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    out.append(b, static_cast<size_t>(n));
    at += n;
  }
  return out;
}

DirLockHolder parse_holder(const std::string& text) {
  DirLockHolder h;
  json j = json::parse(text, nullptr, false);
  if (!j.is_object()) return h;
  if (j.contains("pid") && j["pid"].is_number_integer()) h.pid = j["pid"].get<int64_t>();
  auto str = [&](const char* k) { return j.contains(k) && j[k].is_string() ? j[k].get<std::string>() : ""; };
  h.host = str("host");
  h.command = str("command");
  h.started_at = str("started_at");
  return h;
}

// The holder's record: written once, right after the lock is taken, then fsynced so that a
// refused writer (or a person after a crash) reads all of it or, briefly, nothing.
Status write_holder(int fd, const std::string& path, const DirLockHolder& h) {
  json j = {{"pid", h.pid}, {"host", h.host}, {"command", h.command}, {"started_at", h.started_at}};
  const std::string text = j.dump() + "\n";
  if (::ftruncate(fd, 0) != 0) return io_error("cannot truncate " + path + ": " + errno_text(errno));
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::pwrite(fd, text.data() + done, text.size() - done, static_cast<off_t>(done));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return io_error("cannot write " + path + ": " + errno_text(errno));
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) return io_error("cannot fsync " + path + ": " + errno_text(errno));
  return Status();
}

}  // namespace

std::string DirLockHolder::describe() const {
  if (pid <= 0) return "a writer that has not yet written its name into the lock file";
  std::string s = (command.empty() ? std::string("a process") : command) + " (pid " + std::to_string(pid);
  if (!started_at.empty()) s += ", started " + started_at;
  if (!host.empty()) s += ", on host " + host;
  return s + ")";
}

DirLock::~DirLock() {
  release();
}

DirLock::DirLock(DirLock&& other) noexcept
    : fd_(std::exchange(other.fd_, -1)),
      path_(std::move(other.path_)),
      stale_(std::move(other.stale_)),
      takeover_(std::move(other.takeover_)) {}

DirLock& DirLock::operator=(DirLock&& other) noexcept {
  if (this != &other) {
    release();
    fd_ = std::exchange(other.fd_, -1);
    path_ = std::move(other.path_);
    stale_ = std::move(other.stale_);
    takeover_ = std::move(other.takeover_);
  }
  return *this;
}

Result<DirLock> DirLock::acquire(const std::string& dir, const std::string& command) {
  const std::string path = dir + "/" + kDirLockName;
  // A releasing holder removes the file while it still holds the lock, so the file locked
  // here may have just been unlinked: then it is not the lock any more, and we start over.
  for (int attempt = 0; attempt < 100; ++attempt) {
    const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) return io_error("cannot open the lock file " + path + ": " + errno_text(errno));
    if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
      const int e = errno;
      if (e != EWOULDBLOCK) {
        ::close(fd);
        return io_error("cannot lock " + path + ": " + errno_text(e));
      }
      // The holder writes its name right after locking: give it a moment to do so.
      DirLockHolder h = parse_holder(read_all(fd));
      for (int i = 0; i < 50 && h.pid <= 0; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
        h = parse_holder(read_all(fd));
      }
      ::close(fd);
      std::string what =
          dir + " is in use: another " + h.describe() + " holds " + path + "; wait for it to finish, or stop it";
      if (h.pid > 0) what += " (kill " + std::to_string(h.pid) + (h.host.empty() ? "" : " on " + h.host) + ")";
      return Status(StatusCode::kAlreadyExists, what + " and run this command again");
    }
    struct stat locked {
    }, named{};
    if (::fstat(fd, &locked) != 0 || ::stat(path.c_str(), &named) != 0 || locked.st_ino != named.st_ino ||
        locked.st_dev != named.st_dev) {
      ::close(fd);
      continue;
    }
    DirLock lock;
    lock.fd_ = fd;
    lock.path_ = path;
    // A file with a name in it was left by a holder that died without releasing (an orderly
    // release removes it); the kernel lock died with the process.
    lock.stale_ = parse_holder(read_all(fd));
    DirLockHolder me{static_cast<int64_t>(::getpid()), this_host(), command, utc_now()};
    if (lock.stale_.pid > 0) {
      std::string state;
      if (lock.stale_.host == me.host)
        state = ::kill(static_cast<pid_t>(lock.stale_.pid), 0) != 0 && errno == ESRCH
                    ? "; pid " + std::to_string(lock.stale_.pid) + " is no longer running"
                    : "; pid " + std::to_string(lock.stale_.pid) + " is now another process";
      lock.takeover_ = "took over the stale lock " + path + " of " + lock.stale_.describe() +
                       ", which ended without releasing it" + state;
    }
    ROLD_RETURN_IF_ERROR(write_holder(fd, path, me));  // lock's destructor releases on failure
    return lock;
  }
  return io_error("cannot lock " + path + ": it was removed and created again 100 times in a row");
}

void DirLock::release() {
  if (fd_ < 0) return;
  ::unlink(path_.c_str());  // first, while the lock is held: see acquire()
  ::close(fd_);
  fd_ = -1;
}

}  // namespace rold::shards
