// `rold tsne latents.csv --out tsne.png`: Barnes-Hut t-SNE of latents (docs/server.md for the
// CSV format), a scatter plot coloured by subset, skill or instruction, and the 2-D
// coordinates as CSV beside the PNG.
#include <cstdio>
#include <filesystem>
#include <memory>

#include "commands.h"
#include "rold/shards/file_io.h"
#include "rold/tsne/latents_csv.h"
#include "rold/tsne/plot.h"
#include "rold/tsne/tsne.h"

namespace rold::tools {
namespace {

struct TsneFlags {
  std::string input, out = "tsne.png", coords, color = "subset";
  tsne::TsneOptions options;
};

int run_tsne_command(const TsneFlags& f) {
  // The coordinates default to --out with .csv: never over the input (latents.csv -> out
  // latents.png would otherwise replace the latents with the coordinates).
  const std::string coords =
      f.coords.empty() ? std::filesystem::path(f.out).replace_extension(".csv").string() : f.coords;
  std::error_code ec;
  if (std::filesystem::absolute(coords, ec).lexically_normal() ==
          std::filesystem::absolute(f.input, ec).lexically_normal() ||
      std::filesystem::equivalent(coords, f.input, ec))
    return report_failure("tsne", invalid_argument("the coordinates file " + coords + " would replace the input " +
                                                   f.input + "; choose another --out or --coords"));
  auto table = tsne::read_latents_csv(f.input);
  if (!table.ok()) return report_failure("tsne", table.status());
  const auto& t = table.value();
  auto r = tsne::run_tsne(t.z, t.rows(), t.dim, f.options);
  if (!r.ok()) return report_failure("tsne", r.status());
  const std::vector<std::string>& labels = f.color == "skill"         ? t.skill
                                           : f.color == "instruction" ? t.instruction
                                                                      : t.subset;
  tsne::PlotOptions po;
  char title[160];
  std::snprintf(title, sizeof title, "t-SNE of %zu latents (dim %zu), perplexity %g, by %s", t.rows(), t.dim,
                f.options.perplexity, f.color.c_str());
  po.title = title;
  Status st = tsne::write_scatter_png(f.out, r.value().y, labels, po);
  if (!st.ok()) return report_failure("tsne", st);
  std::string csv = "x,y," + f.color + "\n";
  char buf[64];
  for (size_t i = 0; i < t.rows(); ++i) {
    std::snprintf(buf, sizeof buf, "%.6f,%.6f,", r.value().y[2 * i], r.value().y[2 * i + 1]);
    std::string l = labels[i];
    if (l.find_first_of(",\"\n") != std::string::npos) {
      std::string q = "\"";
      for (char c : l) q += c == '"' ? std::string("\"\"") : std::string(1, c);
      l = q + "\"";
    }
    csv += buf + l + "\n";
  }
  st = shards::write_file_atomic(coords, csv);
  if (!st.ok()) return report_failure("tsne", st);
  std::printf("%s, %s: %zu points, KL %.4f, %.2f s (neighbours and P %.2f s)\n", f.out.c_str(), coords.c_str(),
              t.rows(), r.value().kl, r.value().seconds, r.value().affinity_seconds);
  return kExitOk;
}

}  // namespace

void add_tsne_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<TsneFlags>();
  CLI::App* app = root.add_subcommand("tsne", "Barnes-Hut t-SNE of latents.csv -> PNG scatter + 2-D CSV");
  app->add_option("latents", f->input, "latents.csv (docs/server.md)")->required();
  app->add_option("--out", f->out, "PNG to write");
  app->add_option("--coords", f->coords, "CSV of 2-D coordinates (default: --out with .csv)");
  app->add_option("--color", f->color, "colour by subset, skill or instruction")
      ->check(CLI::IsMember({"subset", "skill", "instruction"}));
  app->add_option("--perplexity", f->options.perplexity, "perplexity")->check(CLI::Range(1.0, 500.0));
  app->add_option("--iterations", f->options.iterations, "gradient steps")->check(CLI::Range(1, 100000));
  app->add_option("--theta", f->options.theta, "Barnes-Hut angle (0: exact, O(N^2) per step)")
      ->check(CLI::Range(0.0, 1.5));
  app->add_option("--seed", f->options.seed, "random seed (same seed, same picture)");
  app->add_option("--threads", f->options.threads, "threads (0 = all cores)");
  app->callback([f, action] { *action = [f] { return run_tsne_command(*f); }; });
}

}  // namespace rold::tools
