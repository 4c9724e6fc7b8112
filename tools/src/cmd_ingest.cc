// `rold ingest`: RLDS/TFDS and robomimic sources -> a filtered, normalized shard set, in
// one streaming pass (ingest/include/rold/ingest/pipeline.h; docs/ingest.md).
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "commands.h"
#include "rold/ingest/pipeline.h"
#include "rold/shards/comm.h"

namespace rold::tools {
namespace {

struct IngestFlags {
  ingest::IngestOptions options;
  std::vector<std::string> subsets;
  bool quiet = false;
  bool allow_data_loss = false;
};

int run_ingest_command(IngestFlags& f) {
  f.options.subsets = f.subsets;
  // Under mpirun or srun, the job's ranks partition the ingest; rank 0 alone reports.
  shards::Comm& comm = shards::Comm::world();
  if (!comm.warning().empty() && comm.is_root()) std::fprintf(stderr, "rold ingest: %s\n", comm.warning().c_str());
  f.options.comm = &comm;
  if (!f.quiet && comm.is_root()) f.options.progress = stderr;
  auto report = ingest::run_ingest(f.options);
  if (!report.ok()) return report_failure(comm.size() > 1 ? "ingest (rank " + std::to_string(comm.rank()) + ")" : "ingest", report.status());
  if (!comm.is_root()) return kExitOk;
  std::printf("%s", ingest::summarize_report(*report).c_str());
  std::printf("report: %s/report.json\n", f.options.output.c_str());
  // Lost source data: the shard set is written and committed all the same, but a script
  // must notice (a resumed or finished run reports what its earlier units lost too).
  const std::string loss = ingest::data_loss_warning(*report);
  if (loss.empty()) return kExitOk;
  std::fflush(stdout);
  std::fprintf(stderr, "rold ingest: WARNING: %s; %s\n", loss.c_str(),
               f.allow_data_loss ? "accepted (--allow-data-loss)" : "--allow-data-loss to accept");
  return f.allow_data_loss ? kExitOk : kExitDataLoss;
}

}  // namespace

void add_ingest_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<IngestFlags>();
  CLI::App* c =
      root.add_subcommand("ingest", "Convert RLDS/TFDS and robomimic sources into a filtered, normalized shard set");
  c->add_option("--registry", f->options.registry, "Subset registry (YAML), e.g. configs/oxe.yaml")->required();
  c->add_option("--input", f->options.input, "Directory of TFDS datasets / robomimic HDF5 files")->required();
  c->add_option("--output", f->options.output, "Shard set directory (resumed when it holds the same ingest)")
      ->required();
  c->add_option("--subsets", f->subsets, "Only these subsets (default: every subset of the registry)")->delimiter(',');
  c->add_option("--workers,--threads", f->options.workers, "Worker threads (default: hardware threads)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--image-encoder", f->options.image_encoder, "builtin, builtin:SEED, trained:PATH, onnx:PATH[?size=S&mean=a,b,c&std=a,b,c&order=rgb|bgr&range=1|255] or none");
  c->add_option("--text-encoder", f->options.text_encoder, "hashed, hashed:DIM, table:PATH or source");
  c->add_option("--image-size", f->options.image_size, "Side of the square output images (default 224)")
      ->check(CLI::PositiveNumber);
  c->add_option("--hdf5-check-seconds", f->options.hdf5_check_seconds,
                 "Deadline of the child process that reads each robomimic file first, which libhdf5's crashes and "
                 "hangs on corrupt files cannot take down (default: 120 s + 1 s per 8 MiB; 0: no check)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--shard-bytes", f->options.target_shard_bytes, "Target output shard size in bytes (default 256 MiB)")
      ->check(CLI::PositiveNumber);
  c->add_flag("--allow-data-loss", f->allow_data_loss,
              "Exit 0 although source records could not be read (corrupt, truncated, undecodable; the "
              "warning is still printed). Without it such a loss exits 5");
  c->add_flag("--quiet", f->quiet, "No progress line");
  c->footer(
      "Exit codes: 0 ok, 1 usage error, 2 data error, 3 I/O error, 4 internal error, 5 source data lost: the\n"
      "shard set is written and committed without the records that could not be read (bad checksum,\n"
      "truncation, undecodable Example or image, unreadable HDF5 dataset), a WARNING line on stderr names the\n"
      "first; --allow-data-loss makes that 0. Episodes a check or the registry filters out are not a loss.\n"
      "One writer per output: while an ingest holds <output>/.rold.lock, a second one there exits 3\n"
      "naming the holder's pid; a killed ingest's lock is taken over by the next.\n"
      "Under mpirun -np N (or srun) the units are split between the ranks (unit i is rank i mod N's), each\n"
      "rank writes its units' shards into the one output, rank 0 holds the lock, gathers the statistics and\n"
      "writes the one manifest last: the shard set of one process. A failed or killed job leaves no manifest\n"
      "and the same command resumes it (docs/ingest.md, Partitioned ingest).");
  c->callback([f, action] { *action = [f] { return run_ingest_command(*f); }; });
}

}  // namespace rold::tools
