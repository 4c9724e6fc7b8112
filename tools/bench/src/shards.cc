#include "rold/bench/shards.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <vector>

#include "timing.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/file_io.h"
#include "rold/shards/reader.h"
#include "rold/shards/synthetic.h"
#include "rold/shards/verify.h"
#include "rold/shards/writer.h"

namespace rold::bench {
namespace {

namespace fs = std::filesystem;

void drop_caches(const std::string& root) {
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file())
      if (auto f = shards::InputFile::open(e.path().string()); f.ok()) f->drop_cache();
}

}  // namespace

Status run_shards_bench(const ShardsBenchOptions& f) {
  std::string base = f.dir;
  if (base.empty()) base = (fs::temp_directory_path() / ("rold-bench-" + std::to_string(::getpid()))).string();
  std::error_code ec;
  fs::create_directories(base, ec);
  if (ec) return io_error("cannot create " + base + ": " + ec.message());

  // A pool of encoded episodes (2 views of ~8 KB images, 512-D float16 features, 768-D
  // language embedding, 9-D state; 20..200 steps), cycled until the target size.
  shards::SyntheticOptions so;
  so.subset = "bench";
  so.min_steps = 20;
  so.max_steps = 200;
  so.image_bytes = 8000;
  so.feature_dim = 512;
  so.language_embedding_dim = 768;
  const uint64_t target = f.size_mib << 20;
  std::vector<shards::EncodedEpisode> pool;
  shards::EpisodeEncoder encoder;
  shards::Episode e;
  uint64_t pool_bytes = 0;
  auto te = Clock::now();
  for (uint64_t id = 0; id < 64; ++id) {
    shards::make_synthetic_episode(id, so, &e);
    pool.push_back(shards::encode_episode(e, &encoder));
    pool_bytes += pool.back().example.size();
  }
  double encode_mbs = pool_bytes / seconds_since(te) / 1e6;
  std::printf("rold bench shards: %llu MiB per run, %d runs, in %s\n", static_cast<unsigned long long>(f.size_mib),
              f.runs, base.c_str());
  std::printf("  crc32c: %s path\n", shards::crc32c_hardware_available() ? "SSE4.2" : "table");
  std::printf("  episode encode (make + serialize, 1 thread): %.0f MB/s\n", encode_mbs);

  std::vector<double> raw_write, write, verify_hot, verify_hot_cpu, verify_cold, stream_hot;
  uint64_t bytes = 0, episodes = 0;
  const std::string raw_path = base + "/raw.bin";
  std::string block(8u << 20, '\x5a');
  for (int run = 0; run < f.runs; ++run) {
    // The disk alone: the same bytes through the same buffered, fsynced file.
    {
      auto t0 = Clock::now();
      ROLD_ASSIGN_OR_RETURN(shards::AtomicFile out, shards::AtomicFile::create(raw_path));
      for (uint64_t w = 0; w < target; w += block.size()) ROLD_RETURN_IF_ERROR(out.append(block));
      ROLD_RETURN_IF_ERROR(out.commit());
      raw_write.push_back(target / seconds_since(t0) / 1e6);
      fs::remove(raw_path);
    }
    const std::string root = base + "/set-" + std::to_string(run);
    fs::remove_all(root);
    auto t0 = Clock::now();
    ROLD_ASSIGN_OR_RETURN(auto writer, shards::ShardSetWriter::create(root));
    bytes = 0;
    episodes = 0;
    for (size_t i = 0; bytes < target; ++i, ++episodes) {
      const shards::EncodedEpisode& ep = pool[i % pool.size()];
      ROLD_RETURN_IF_ERROR(writer->add(ep));
      bytes += ep.example.size() + 16;
    }
    ROLD_RETURN_IF_ERROR(writer->finish());
    write.push_back(bytes / seconds_since(t0) / 1e6);

    // Hot: the set is in the page cache, so this measures rold, not the disk.
    t0 = Clock::now();
    double c0 = cpu_seconds();
    shards::VerifyReport r = shards::verify_shard_set(root);
    verify_hot.push_back(r.bytes_checked / seconds_since(t0) / 1e6);
    verify_hot_cpu.push_back(r.bytes_checked / (cpu_seconds() - c0) / 1e6);
    if (!r.ok()) return internal_error("verify failed: " + r.problems[0].to_string());

    t0 = Clock::now();
    ROLD_ASSIGN_OR_RETURN(auto set, shards::ShardSet::open(root));
    ROLD_ASSIGN_OR_RETURN(auto stream, shards::EpisodeStream::open(set));
    uint64_t n = 0;
    for (;;) {
      ROLD_ASSIGN_OR_RETURN(bool got, stream->next(&e));
      if (!got) break;
      ++n;
    }
    stream_hot.push_back(bytes / seconds_since(t0) / 1e6);
    if (n != episodes) return internal_error("stream returned a wrong episode count");

    drop_caches(root);
    t0 = Clock::now();
    r = shards::verify_shard_set(root);
    verify_cold.push_back(r.bytes_checked / seconds_since(t0) / 1e6);
    if (run + 1 < f.runs || !f.keep) fs::remove_all(root);
  }

  std::printf("  episodes per run: %llu (%.1f MB each on average)\n", static_cast<unsigned long long>(episodes),
              bytes / 1e6 / std::max<uint64_t>(episodes, 1));
  std::printf("  raw disk write (buffered + fsync):     median %7.0f MB/s\n", median(raw_write));
  std::printf("  shard write (frame + crc + index + fsync): median %7.0f MB/s  (%.2fx of raw disk)\n", median(write),
              median(write) / median(raw_write));
  std::printf(
      "  read + verify, page cache (1 core):    median %7.0f MB/s wall, %.0f MB per CPU-second (target >= 1500)\n",
      median(verify_hot), median(verify_hot_cpu));
  std::printf("  stream + decode episodes, page cache:  median %7.0f MB/s\n", median(stream_hot));
  std::printf("  read + verify, cold cache (disk):      median %7.0f MB/s\n", median(verify_cold));
  if (!f.keep) fs::remove_all(base);
  return {};
}

}  // namespace rold::bench
