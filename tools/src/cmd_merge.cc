// `rold merge A B ... -o C`: shard sets ingested separately become one (shards copied byte
// for byte, statistics merged, not recomputed; ingest/include/rold/ingest/merge.h,
// docs/ingest.md).
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "commands.h"
#include "rold/ingest/merge.h"
#include "rold/ingest/pipeline.h"

namespace rold::tools {
namespace {

struct MergeFlags {
  ingest::MergeOptions options;
  bool quiet = false;
};

int run_merge_command(MergeFlags& f) {
  if (!f.quiet) f.options.progress = stderr;
  auto report = ingest::merge_shard_sets(f.options);
  if (!report.ok()) return report_failure("merge", report.status());
  std::printf("%s", ingest::summarize_report(*report).c_str());
  std::printf("report: %s/report.json\n", f.options.output.c_str());
  return kExitOk;
}

}  // namespace

void add_merge_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<MergeFlags>();
  CLI::App* c = root.add_subcommand("merge", "Merge shard sets ingested separately into one (statistics merged)");
  c->add_option("inputs", f->options.inputs, "Two or more complete shard sets of rold ingest or rold merge")
      ->required()
      ->expected(2, -1);
  c->add_option("-o,--output", f->options.output, "The merged shard set (a new directory)")->required();
  c->add_option("--registry", f->options.registry,
                "The registry whose defaults and checks derive the merged normalization and filter report "
                "(default: the one the inputs were ingested with)");
  c->add_flag("--quiet", f->quiet, "No progress lines");
  c->footer(
      "Shard files are copied byte for byte (checked against their manifest entries) and numbered anew in\n"
      "the output, the inputs' shards in the order given. A subset in several inputs is merged when their\n"
      "ingest settings (encoders, image size, JPEG quality) and episode keys agree; its statistics are the\n"
      "inputs' mergeable statistics merged and its normalization and filter report are derived from them\n"
      "as rold ingest derives them. Any error leaves no output. Exit codes: 0 ok, 1 usage error, 2 data\n"
      "error (damaged input, conflicting subsets), 3 I/O error (missing input, existing output).");
  c->callback([f, action] { *action = [f] { return run_merge_command(*f); }; });
}

}  // namespace rold::tools
