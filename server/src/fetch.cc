// Fetch: a checkpoint file in chunks of kChunkBytes, each with its CRC32C, max_chunks per
// request (server/PROTOCOL.md, "Fetch").
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <vector>

#include "rold/server/catalog.h"
#include "rold/shards/crc32c.h"

#include "service_impl.h"

namespace rold::server {
using namespace detail;
using shards::crc32c;

void Service::Impl::on_fetch(const rold_dds_FetchRequest& r) {
  FetchJob j{str(r.client_id), str(r.checkpoint_id), str(r.file), r.request_id, r.first_chunk, r.max_chunks};
  if (bad_id(j.client_id)) return;  // nowhere to send a reply
  if (bad_id(j.checkpoint_id) || j.file.size() > kMaxIdLength)
    return fetch_error(j, rold_dds_ERR_BAD_REQUEST, "checkpoint_id and file must be 1..256 characters");
  if (!submit(j.client_id, [this, j] { do_fetch(j); })) {
    ++counters.busy;
    fetch_error(j, rold_dds_ERR_BUSY, "too many requests in flight; retry later");
  }
}

void Service::Impl::do_fetch(const FetchJob& j) {
  auto meta = catalog.find(j.checkpoint_id);
  if (!meta) return fetch_error(j, rold_dds_ERR_UNKNOWN_CHECKPOINT, "unknown checkpoint '" + j.checkpoint_id + "'");
  const CheckpointFile* f = nullptr;
  for (const auto& cf : meta->files)
    if (cf.name == j.file) f = &cf;
  if (!f)
    return fetch_error(j, rold_dds_ERR_UNKNOWN_FILE,
                       "checkpoint '" + j.checkpoint_id + "' has no file '" + j.file + "'");
  if (j.max_chunks == 0 || j.max_chunks > rold_dds_MAX_CHUNKS_PER_REQUEST)
    return fetch_error(j, rold_dds_ERR_OVERSIZE,
                       "max_chunks must be 1.." + std::to_string(rold_dds_MAX_CHUNKS_PER_REQUEST));
  uint32_t count = std::max<uint32_t>(f->chunk_count, 1);  // an empty file is one empty chunk
  if (j.first_chunk >= count)
    return fetch_error(j, rold_dds_ERR_BAD_REQUEST,
                       "first_chunk " + std::to_string(j.first_chunk) + " >= chunk_count " + std::to_string(count));
  // Each chunk is read from the file as the catalog checked it: a file changed on disk since
  // the scan gets an error, not its new bytes under the old sha256 (issue 17).
  if (Status st = still_as_catalogued(*f); !st.ok()) return fetch_error(j, rold_dds_ERR_IO, st.message());
  int fd = ::open(f->path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return fetch_error(j, rold_dds_ERR_IO, "cannot open " + f->name + ": " + std::strerror(errno));
  std::vector<uint8_t> buf(kChunkBytes);
  uint32_t end = std::min<uint64_t>(count, uint64_t(j.first_chunk) + j.max_chunks);
  for (uint32_t i = j.first_chunk; i < end; ++i) {
    uint64_t off = uint64_t(i) * kChunkBytes;
    size_t want = static_cast<size_t>(std::min<uint64_t>(kChunkBytes, f->size - std::min(f->size, off)));
    ssize_t got = want ? ::pread(fd, buf.data(), want, static_cast<off_t>(off)) : 0;
    if (Status st = still_as_catalogued(*f); !st.ok()) {
      ::close(fd);
      return fetch_error(j, rold_dds_ERR_IO, st.message());
    }
    if (got != static_cast<ssize_t>(want)) {
      ::close(fd);
      return fetch_error(j, rold_dds_ERR_IO, f->name + " changed or is unreadable at chunk " + std::to_string(i));
    }
    rold_dds_FetchChunk c{};
    c.client_id = const_cast<char*>(j.client_id.c_str());
    c.request_id = j.request_id;
    c.code = rold_dds_ERR_OK;
    c.message = const_cast<char*>("");
    c.checkpoint_id = const_cast<char*>(j.checkpoint_id.c_str());
    c.file = const_cast<char*>(f->name.c_str());
    c.index = i;
    c.chunk_count = count;
    c.file_size = f->size;
    c.file_sha256 = const_cast<char*>(f->sha256.c_str());
    c.crc32c = crc32c(buf.data(), want);
    c.last_in_reply = (i + 1 == end);
    c.data._maximum = c.data._length = static_cast<uint32_t>(want);
    c.data._buffer = buf.data();
    c.data._release = false;
    dds_return_t rc = dds_write(reply_writer(w_chunk, &IdentityWriters::chunk, j.client_id), &c);
    if (rc < 0) {
      log("fetch " + j.checkpoint_id + "/" + j.file + " for " + j.client_id + ": write failed: " + dds_strretcode(rc));
      break;
    }
    ++counters.chunks_sent;
  }
  ::close(fd);
}

void Service::Impl::fetch_error(const FetchJob& j, int32_t code, const std::string& msg) {
  rold_dds_FetchChunk c{};
  c.client_id = const_cast<char*>(j.client_id.c_str());
  c.request_id = j.request_id;
  c.code = code;
  c.message = const_cast<char*>(msg.c_str());
  c.checkpoint_id = const_cast<char*>(j.checkpoint_id.c_str());
  c.file = const_cast<char*>(j.file.c_str());
  c.file_sha256 = const_cast<char*>("");
  c.last_in_reply = true;
  ++counters.replies_error;
  dds_write(reply_writer(w_chunk, &IdentityWriters::chunk, j.client_id), &c);
}

}  // namespace rold::server
