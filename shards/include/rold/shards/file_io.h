// File primitives: whole-file reads, positioned reads, and writes that become visible
// only when complete (temporary name, fsync, rename, fsync of the directory).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "rold/shards/status.h"

namespace rold::shards {

// Reads a whole (small) file: manifests, indexes, configs.
Result<std::string> read_file(const std::string& path);

// Writes data to path atomically: readers see the old file or the new one, never a mix.
Status write_file_atomic(const std::string& path, std::string_view data);

// fsync of a directory, so that a rename inside it survives a crash.
Status fsync_dir(const std::string& dir);

// A file's modification time in nanoseconds of the filesystem clock (0 when it cannot be
// read): with the size, what tells a changed file without reading it.
int64_t mtime_ns(const std::string& path);

// A read-only file for sequential and positioned reads.
class InputFile {
 public:
  InputFile() = default;
  ~InputFile();
  InputFile(InputFile&& other) noexcept;
  InputFile& operator=(InputFile&& other) noexcept;
  InputFile(const InputFile&) = delete;
  InputFile& operator=(const InputFile&) = delete;

  static Result<InputFile> open(const std::string& path);

  const std::string& path() const { return path_; }
  uint64_t size() const { return size_; }
  // Reads up to n bytes at the current position; returns the count (0 at end of file).
  Result<size_t> read(void* dst, size_t n);
  // Reads exactly n bytes at offset, or fails naming the offset.
  Status pread_exact(uint64_t offset, void* dst, size_t n) const;
  // Tells the kernel the file will be read once, front to back.
  void advise_sequential() const;
  // Drops this file's clean pages from the page cache (benchmarks of cold reads).
  void drop_cache() const;

 private:
  int fd_ = -1;
  uint64_t size_ = 0;
  std::string path_;
};

// A file written under "<path>.tmp" and moved to path by commit(). Buffered; if the object
// is destroyed without commit(), the temporary file is removed and path is untouched.
class AtomicFile {
 public:
  AtomicFile() = default;
  ~AtomicFile();
  AtomicFile(AtomicFile&& other) noexcept;
  AtomicFile& operator=(AtomicFile&& other) noexcept;
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  static Result<AtomicFile> create(const std::string& path);

  const std::string& path() const { return path_; }
  uint64_t bytes_written() const { return written_; }
  Status append(std::string_view data);
  // Flush, fsync, rename to the final name, fsync the directory.
  Status commit();
  // Remove the temporary file; path is untouched.
  void abandon();

 private:
  Status flush();

  int fd_ = -1;
  std::string path_;
  std::string tmp_path_;
  std::string buffer_;
  uint64_t written_ = 0;
};

// The directory part of a path ("." when there is none).
std::string dir_of(const std::string& path);

}  // namespace rold::shards
