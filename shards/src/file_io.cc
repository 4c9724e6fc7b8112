#include "rold/shards/file_io.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>

namespace rold::shards {
namespace {

constexpr size_t kWriteBuffer = 4u << 20;

Status errno_status(const std::string& what, const std::string& path) {
  return io_error(what + ": " + std::strerror(errno)).at_file(path);
}

}  // namespace

std::string dir_of(const std::string& path) {
  auto slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  if (slash == 0) return "/";
  return path.substr(0, slash);
}

Result<std::string> read_file(const std::string& path) {
  ROLD_ASSIGN_OR_RETURN(InputFile f, InputFile::open(path));
  std::string data(f.size(), '\0');
  ROLD_RETURN_IF_ERROR(f.pread_exact(0, data.data(), data.size()));
  return data;
}

Status fsync_dir(const std::string& dir) {
  int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return errno_status("cannot open directory", dir);
  int rc = ::fsync(fd);
  int saved = errno;
  ::close(fd);
  errno = saved;
  if (rc != 0) return errno_status("fsync of directory failed", dir);
  return {};
}

int64_t mtime_ns(const std::string& path) {
  std::error_code ec;
  auto t = std::filesystem::last_write_time(path, ec);
  return ec ? 0 : std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
}

Status write_file_atomic(const std::string& path, std::string_view data) {
  ROLD_ASSIGN_OR_RETURN(AtomicFile f, AtomicFile::create(path));
  ROLD_RETURN_IF_ERROR(f.append(data));
  return f.commit();
}

// ---- InputFile ---------------------------------------------------------------

InputFile::~InputFile() {
  if (fd_ >= 0) ::close(fd_);
}
InputFile::InputFile(InputFile&& o) noexcept : fd_(o.fd_), size_(o.size_), path_(std::move(o.path_)) {
  o.fd_ = -1;
}
InputFile& InputFile::operator=(InputFile&& o) noexcept {
  if (this != &o) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = o.fd_;
    size_ = o.size_;
    path_ = std::move(o.path_);
    o.fd_ = -1;
  }
  return *this;
}

Result<InputFile> InputFile::open(const std::string& path) {
  InputFile f;
  f.path_ = path;
  f.fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (f.fd_ < 0) {
    if (errno == ENOENT) return not_found("no such file").at_file(path);
    return errno_status("cannot open", path);
  }
  struct stat st {};
  if (::fstat(f.fd_, &st) != 0) return errno_status("cannot stat", path);
  if (!S_ISREG(st.st_mode)) return invalid_argument("not a regular file").at_file(path);
  f.size_ = static_cast<uint64_t>(st.st_size);
  return f;
}

Result<size_t> InputFile::read(void* dst, size_t n) {
  for (;;) {
    ssize_t got = ::read(fd_, dst, n);
    if (got >= 0) return static_cast<size_t>(got);
    if (errno != EINTR) return errno_status("read failed", path_);
  }
}

Status InputFile::pread_exact(uint64_t offset, void* dst, size_t n) const {
  auto* p = static_cast<char*>(dst);
  size_t done = 0;
  while (done < n) {
    ssize_t got = ::pread(fd_, p + done, n - done, static_cast<off_t>(offset + done));
    if (got < 0) {
      if (errno == EINTR) continue;
      return errno_status("read failed", path_).at_offset(offset + done);
    }
    if (got == 0)
      return data_loss("file ends after " + std::to_string(offset + done) + " bytes, wanted " +
                       std::to_string(n) + " bytes at this offset")
          .at_file(path_)
          .at_offset(offset);
    done += static_cast<size_t>(got);
  }
  return {};
}

void InputFile::advise_sequential() const { ::posix_fadvise(fd_, 0, 0, POSIX_FADV_SEQUENTIAL); }
void InputFile::drop_cache() const { ::posix_fadvise(fd_, 0, 0, POSIX_FADV_DONTNEED); }

// ---- AtomicFile --------------------------------------------------------------

AtomicFile::~AtomicFile() { abandon(); }
AtomicFile::AtomicFile(AtomicFile&& o) noexcept
    : fd_(o.fd_), path_(std::move(o.path_)), tmp_path_(std::move(o.tmp_path_)),
      buffer_(std::move(o.buffer_)), written_(o.written_) {
  o.fd_ = -1;
}
AtomicFile& AtomicFile::operator=(AtomicFile&& o) noexcept {
  if (this != &o) {
    abandon();
    fd_ = o.fd_;
    path_ = std::move(o.path_);
    tmp_path_ = std::move(o.tmp_path_);
    buffer_ = std::move(o.buffer_);
    written_ = o.written_;
    o.fd_ = -1;
  }
  return *this;
}

Result<AtomicFile> AtomicFile::create(const std::string& path) {
  AtomicFile f;
  f.path_ = path;
  f.tmp_path_ = path + ".tmp";
  f.fd_ = ::open(f.tmp_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (f.fd_ < 0) return errno_status("cannot create", f.tmp_path_);
  f.buffer_.reserve(kWriteBuffer);
  return f;
}

Status AtomicFile::flush() {
  const char* p = buffer_.data();
  size_t left = buffer_.size();
  while (left > 0) {
    ssize_t put = ::write(fd_, p, left);
    if (put < 0) {
      if (errno == EINTR) continue;
      return errno_status("write failed", tmp_path_).at_offset(written_ - left);
    }
    p += put;
    left -= static_cast<size_t>(put);
  }
  buffer_.clear();
  return {};
}

Status AtomicFile::append(std::string_view data) {
  assert(fd_ >= 0);
  written_ += data.size();
  if (buffer_.size() + data.size() <= kWriteBuffer) {
    buffer_.append(data);
    return {};
  }
  ROLD_RETURN_IF_ERROR(flush());
  if (data.size() >= kWriteBuffer) {  // large payloads go straight through
    buffer_.assign(data);
    Status s = flush();
    buffer_.reserve(kWriteBuffer);
    return s;
  }
  buffer_.append(data);
  return {};
}

Status AtomicFile::commit() {
  assert(fd_ >= 0);
  ROLD_RETURN_IF_ERROR(flush());
  if (::fsync(fd_) != 0) return errno_status("fsync failed", tmp_path_);
  if (::close(fd_) != 0) {
    fd_ = -1;
    return errno_status("close failed", tmp_path_);
  }
  fd_ = -1;
  if (::rename(tmp_path_.c_str(), path_.c_str()) != 0) {
    Status s = errno_status("cannot rename " + tmp_path_ + " to final name", path_);
    ::unlink(tmp_path_.c_str());
    return s;
  }
  return fsync_dir(dir_of(path_));
}

void AtomicFile::abandon() {
  if (fd_ < 0) return;
  ::close(fd_);
  fd_ = -1;
  ::unlink(tmp_path_.c_str());
}

}  // namespace rold::shards
