// `rold bench shards|train|infer|serve|ingest|data`: the flags and --help of the benches;
// the benches themselves, and their reports, are tools/bench (rold/bench/*.h).
#include <memory>

#include "commands.h"
#include "rold/bench/data.h"
#include "rold/bench/ingest.h"
#include "rold/bench/model.h"
#include "rold/bench/serve.h"
#include "rold/bench/shards.h"
#include "rold/server/dds.h"

namespace rold::tools {
namespace {

// The exit code of a bench, after "rold <command>: <status>" when it failed.
int to_exit_code(const std::string& command, const Status& st) {
  return st.ok() ? kExitOk : report_failure(command, st);
}

void add_shards(CLI::App& parent, Action* action) {
  auto f = std::make_shared<bench::ShardsBenchOptions>();
  CLI::App* c = parent.add_subcommand("shards", "Write and read+verify throughput of the shard format");
  c->add_option("--size-mib", f->size_mib, "Episode bytes per run")->check(CLI::PositiveNumber);
  c->add_option("--runs", f->runs, "Runs; medians are reported")->check(CLI::PositiveNumber);
  c->add_option("--dir", f->dir, "Scratch directory (default: a new one under $TMPDIR or /tmp)");
  c->add_flag("--keep", f->keep, "Keep the last shard set written");
  c->callback([f, action] { *action = [f] { return to_exit_code("bench", bench::run_shards_bench(*f)); }; });
}

void add_model(CLI::App& parent, Action* action, bool infer) {
  auto o = std::make_shared<bench::BenchOptions>();
  auto kind = std::make_shared<std::string>(trainer::model_kind_name(o->kind));
  CLI::App* m =
      parent.add_subcommand(infer ? "infer" : "train", infer ? "Time denoising steps and action-chunk sampling"
                                                             : "Time training steps (forward, backward, Adam)");
  m->add_option("--preset", o->preset, "paper | small | tiny")->check(CLI::IsMember({"paper", "small", "tiny"}));
  m->add_option("--kind", *kind, infer ? "lpg | dp" : "ata | act | lisa | lpg | dp")
      ->check(CLI::IsMember({"ata", "act", "lisa", "lpg", "dp"}));
  m->add_option("--batch", o->batch, "Batch size")->check(CLI::PositiveNumber);
  m->add_option("--steps", o->steps, "Timed runs of each figure, median reported (after 3 warm-up runs)")
      ->check(CLI::PositiveNumber);
  m->add_flag("--cpu-time", o->cpu_time, "Measure process CPU time instead of wall time (loaded machines)");
  m->add_option("--threads", o->threads,
                infer ? "Inference-session threads (0 = one)"
                      : "Data-parallel replicas, one thread each with single-threaded BLAS (0 = hardware threads)");
  if (!infer) {
    m->add_flag("--mpi", o->mpi,
                "Data-parallel over the ranks of an MPI job (mpirun -np N rold bench train --mpi): --batch is "
                "the global batch; prints compute and MPI_Allreduce time and bytes per step");
    m->add_option("--bucket-mib", o->bucket_mib, "--mpi: MPI_Allreduce bucket size in MiB")
        ->check(CLI::PositiveNumber);
  }
  if (infer)
    m->add_flag("!--no-sweep", o->sweep, "Only the step, decode and DDIM-50 figures (no ODE, no sampler sweep)");
  if (infer)
    m->add_option("--checkpoint", o->checkpoint,
                  "A model.safetensors (lpg or dp) instead of random weights of --preset")
        ->check(CLI::ExistingFile);
  m->callback([o, kind, infer, action] {
    o->kind = trainer::parse_model_kind(*kind).value();  // one of the names checked above
    *action = [o, infer] {
      return to_exit_code("bench", infer ? bench::run_infer_bench(*o) : bench::run_train_bench(*o));
    };
  });
}

void add_serve(CLI::App& parent, Action* action) {
  struct Flags {
    bench::ServeBenchOptions options;
    // --echo: the ping-pong's echo side (run by the bench itself as a child process).
    bool echo = false;
    uint32_t domain = 0;
    std::string partition;
  };
  auto f = std::make_shared<Flags>();
  bench::ServeBenchOptions& o = f->options;
  CLI::App* s = parent.add_subcommand("serve", "Round trips and concurrency of `rold serve` over loopback");
  s->add_option("--checkpoints", o.checkpoints, "checkpoints to serve (default: an untrained ATA and LPG of --preset)");
  s->add_option("--encode", o.encode_id, "checkpoint id for encode and latents (with --checkpoints)");
  s->add_option("--act", o.act_id, "policy checkpoint id for act (with --checkpoints)");
  s->add_option("--preset", o.preset, "preset of the generated checkpoints")
      ->check(CLI::IsMember({"paper", "small", "tiny"}));
  s->add_option("--shards", o.shards, "the server's --shards root (latents/s)");
  s->add_option("--shard-set", o.shard_set, "shard set under --shards for latents");
  s->add_option("--latents", o.latents, "latents per stream")->check(CLI::Range(1u, 1u << 20));
  s->add_option("--clients", o.clients, "concurrent clients")->check(CLI::Range(1, 48));
  s->add_option("--seconds", o.seconds, "duration of the concurrent phase")->check(CLI::PositiveNumber);
  s->add_option("--samples", o.samples, "round trips per sequential figure")->check(CLI::Range(10, 100000));
  s->add_flag("--security", o.security,
              "DDS Security: material made for the run, every client as identity client1 (no ping-pong)");
  s->add_flag("--echo", f->echo, "internal: the ping-pong's echo process")->group("");
  s->add_option("--domain", f->domain, "internal: --echo's domain")->group("");
  s->add_option("--partition", f->partition, "internal: --echo's partition")->group("");
  s->callback([f, action] {
    *action = [f] {
      int rc = f->echo ? to_exit_code("bench serve --echo", bench::run_serve_echo(f->domain, f->partition))
                       : to_exit_code("bench serve", bench::run_serve_bench(f->options));
      server::shutdown_dds();
      return rc;
    };
  });
}

void add_ingest(CLI::App& parent, Action* action) {
  auto b = std::make_shared<bench::IngestBenchOptions>();
  CLI::App* bi =
      parent.add_subcommand("ingest", "Ingest throughput on a generated OXE-like subset vs the JPEG-decode bound");
  bi->add_option("--size-mib", b->size_mib, "Input size to generate")->check(CLI::PositiveNumber);
  bi->add_option("--dir", b->dir, "Scratch directory (input is reused when present)");
  bi->add_option("--workers", b->workers, "Worker threads")->check(CLI::NonNegativeNumber);
  bi->add_option("--steps", b->steps, "Steps per episode")->check(CLI::PositiveNumber);
  bi->add_flag("--keep", b->keep, "Keep the generated input");
  bi->callback([b, action] { *action = [b] { return to_exit_code("bench", bench::run_ingest_bench(*b)); }; });
}

void add_data(CLI::App& parent, Action* action) {
  auto d = std::make_shared<bench::DataBenchOptions>();
  CLI::App* c = parent.add_subcommand("data", "Window-sampler throughput (windows/s of next()) on a synthetic set or --shards");
  c->add_option("--episodes", d->episodes, "Episodes per subset (2 subsets)")->check(CLI::PositiveNumber);
  c->add_option("--batch", d->batch, "Windows per batch")->check(CLI::PositiveNumber);
  c->add_option("--batches", d->batches, "Batches per run")->check(CLI::PositiveNumber);
  c->add_option("--runs", d->runs, "Runs; the median is reported")->check(CLI::PositiveNumber);
  c->add_option("--shards", d->shards, "Sample this shard set instead of the synthetic one");
  c->add_option("--subsets", d->subsets, "Subsets of --shards (default: all)");
  c->add_flag("--all-views", d->all_views, "Every view's feature per window (data.all_views)");
  c->add_option("--image-shift", d->image_shift, "Random-shift augmentation in pixels (data.image_shift)")
      ->check(CLI::NonNegativeNumber);
  c->callback([d, action] { *action = [d] { return to_exit_code("bench data", bench::run_data_bench(*d)); }; });
}

}  // namespace

void add_bench_command(CLI::App& root, Action* action) {
  CLI::App* app = root.add_subcommand("bench", "Measure rold's throughput on this machine");
  app->require_subcommand(1);
  // In the order `rold bench --help` has always listed them.
  add_shards(*app, action);
  add_model(*app, action, false);
  add_model(*app, action, true);
  add_serve(*app, action);
  add_ingest(*app, action);
  add_data(*app, action);
}

}  // namespace rold::tools
