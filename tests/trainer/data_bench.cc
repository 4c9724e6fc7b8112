// Timing tool for the window sampler (not a test; build target data_bench):
//   data_bench [episodes] [batch] [batches] [runs]
// Writes a synthetic set (2 subsets, 20..60 steps, 2 views of F = 512 features, E = 512) to a
// temporary directory, then times next() with the prefetch thread: windows/s per run and the
// median.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <unistd.h>
#include <vector>

#include "rold/normalize/stats.h"
#include "rold/shards/synthetic.h"
#include "rold/shards/writer.h"
#include "rold/trainer/data.h"

using namespace rold;

int main(int argc, char** argv) {
  const int episodes = argc > 1 ? std::atoi(argv[1]) : 200;
  const int B = argc > 2 ? std::atoi(argv[2]) : 256;
  const int batches = argc > 3 ? std::atoi(argv[3]) : 100;
  const int runs = argc > 4 ? std::atoi(argv[4]) : 5;
  const std::string root =
      (std::filesystem::temp_directory_path() / ("rold-data-bench-" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(root);
  {
    auto w = shards::ShardSetWriter::create(root).value();
    normalize::Normalization n;
    for (auto& d : n.dims) {
      d.real = true;
      d.low = 0;
      d.high = 1e6;
    }
    shards::Episode e;
    for (const char* name : {"alpha", "beta"}) {
      shards::SyntheticOptions o;
      o.subset = name;
      o.min_steps = 20;
      o.max_steps = 60;
      o.images = false;
      o.feature_dim = 512;
      o.language_embedding_dim = 512;
      for (int i = 0; i < episodes; ++i) {
        shards::make_synthetic_episode(uint64_t(i), o, &e);
        if (Status s = w->add(e); !s.ok()) return std::fprintf(stderr, "%s\n", s.to_string().c_str()), 2;
      }
      w->set_section(name, "normalization", n.to_json());
    }
    if (Status s = w->finish(); !s.ok()) return std::fprintf(stderr, "%s\n", s.to_string().c_str()), 2;
  }
  std::vector<double> rates;
  for (int run = 0; run < runs; ++run) {
    trainer::WindowOptions o;
    o.shards = root;
    o.seed = uint64_t(run + 1);
    auto s = trainer::WindowSampler::open(o);
    if (!s.ok()) return std::fprintf(stderr, "%s\n", s.status().to_string().c_str()), 2;
    trainer::Batch b;
    auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < batches; ++i)
      if (Status st = (*s)->next(B, &b); !st.ok()) return std::fprintf(stderr, "%s\n", st.to_string().c_str()), 2;
    double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    rates.push_back(double(B) * batches / sec);
    std::printf("run %d: %.0f windows/s (%d batches of %d, h 16, F 512, E 512)\n", run, rates.back(), batches, B);
  }
  std::sort(rates.begin(), rates.end());
  std::printf("median: %.0f windows/s\n", rates[rates.size() / 2]);
  std::filesystem::remove_all(root);
  return 0;
}
