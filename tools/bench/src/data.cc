#include "rold/bench/data.h"

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "timing.h"
#include "rold/normalize/stats.h"
#include "rold/shards/synthetic.h"
#include "rold/shards/writer.h"
#include "rold/trainer/data.h"

namespace rold::bench {
namespace {

// Two subsets of `episodes` synthetic episodes each, with an identity-like normalization.
Status write_set(const std::string& root, int episodes) {
  ROLD_ASSIGN_OR_RETURN(auto w, shards::ShardSetWriter::create(root));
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
      ROLD_RETURN_IF_ERROR(w->add(e));
    }
    w->set_section(name, "normalization", n.to_json());
  }
  return w->finish();
}

Status time_runs(const DataBenchOptions& opt, const std::string& root) {
  std::vector<double> rates;
  for (int run = 0; run < opt.runs; ++run) {
    trainer::WindowOptions o;
    o.shards = {root};
    o.subsets = opt.subsets;
    o.all_views = opt.all_views;
    o.image_shift = opt.image_shift;
    o.seed = uint64_t(run + 1);
    ROLD_ASSIGN_OR_RETURN(auto s, trainer::WindowSampler::open(o));
    trainer::Batch b;
    auto t0 = Clock::now();
    for (int i = 0; i < opt.batches; ++i) ROLD_RETURN_IF_ERROR(s->next(opt.batch, &b));
    double sec = seconds_since(t0);
    rates.push_back(double(opt.batch) * opt.batches / sec);
    std::printf("run %d: %.0f windows/s (%d batches of %d, h %d, F %d, V %d, E %d, image_shift %d)\n", run,
                rates.back(), opt.batches, opt.batch, s->horizon(), s->feature_dim(), s->views_per_sample(),
                s->lang_dim(), opt.image_shift);
  }
  std::printf("median: %.0f windows/s\n", median(rates));
  return {};
}

}  // namespace

Status run_data_bench(const DataBenchOptions& opt) {
  if (!opt.shards.empty()) return time_runs(opt, opt.shards);
  const std::string root =
      (std::filesystem::temp_directory_path() / ("rold-data-bench-" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(root);
  Status st = write_set(root, opt.episodes);
  if (st.ok()) st = time_runs(opt, root);
  std::filesystem::remove_all(root);
  return st;
}

}  // namespace rold::bench
