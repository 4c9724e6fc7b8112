// The experiment's figures: Wilson intervals, the summary table and Table 1 as markdown.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "rold/experiment/experiment.h"
#include "rold/tsne/plot.h"

namespace rold::experiment {
using nlohmann::json;

std::pair<double, double> wilson_interval(int k, int n, double z) {
  if (n <= 0) return {0.0, 1.0};
  const double p = double(k) / n, z2 = z * z;
  const double centre = (p + z2 / (2 * n)) / (1 + z2 / n);
  const double half = z * std::sqrt(p * (1 - p) / n + z2 / (4.0 * n * n)) / (1 + z2 / n);
  return {std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

namespace {

// Per row and task: the mean of the cells' rates (qualities and seeds) and the pooled counts.
struct Agg {
  double rate_sum = 0;
  int cells = 0, successes = 0, episodes = 0;
  double rate() const { return cells ? rate_sum / cells : 0; }
};

std::map<std::string, std::map<std::string, Agg>> aggregate(const std::vector<json>& cells) {
  std::map<std::string, std::map<std::string, Agg>> a;
  for (const auto& c : cells) {
    Agg& g = a[c.value("row", "")][c.value("task", "")];
    g.rate_sum += c.value("success_rate", 0.0);
    g.cells += 1;
    g.successes += c.value("successes", 0);
    g.episodes += c.value("episodes", 0);
  }
  return a;
}

// The average over the configuration's tasks, when every task has cells.
bool row_average(const ExperimentConfig& cfg, const std::map<std::string, Agg>& row, Agg* avg) {
  *avg = {};
  for (const auto& t : cfg.tasks) {
    auto it = row.find(t);
    if (it == row.end()) return false;
    avg->rate_sum += it->second.rate();
    avg->cells += 1;
    avg->successes += it->second.successes;
    avg->episodes += it->second.episodes;
  }
  return avg->cells > 0;
}

// Per configured row present in the cells: its tasks and, when every task has cells, "avg".
std::map<std::string, std::map<std::string, Agg>> shown_rows(const ExperimentConfig& cfg,
                                                             const std::vector<json>& cells) {
  const auto a = aggregate(cells);
  std::map<std::string, std::map<std::string, Agg>> shown;
  for (const auto& m : cfg.methods) {
    auto it = a.find(m);
    if (it == a.end()) continue;
    shown[m] = it->second;
    Agg avg;
    if (row_average(cfg, it->second, &avg)) shown[m]["avg"] = avg;
  }
  return shown;
}

}  // namespace

json summary_table(const ExperimentConfig& cfg, const std::vector<json>& cells) {
  json t = json::object();
  for (const auto& [m, row] : shown_rows(cfg, cells))
    for (const auto& [col, g] : row) t[m][col] = g.rate();
  return t;
}

std::string table_markdown(const ExperimentConfig& cfg, const std::vector<json>& cells) {
  std::vector<std::string> cols = cfg.tasks;
  cols.push_back("avg");
  const auto shown = shown_rows(cfg, cells);
  // The best rate per column (bold; ties all bold).
  std::map<std::string, double> best;
  for (const auto& [m, row] : shown)
    for (const auto& [col, g] : row) best[col] = std::max(best.count(col) ? best[col] : -1.0, g.rate());
  std::string s = "| method |";
  for (const auto& c : cols) s += " " + c + " |";
  s += "\n|---|";
  for (size_t i = 0; i < cols.size(); ++i) s += "---|";
  s += "\n";
  char buf[96];
  for (const auto& m : cfg.methods) {
    const MethodSpec spec = find_method(m).value();
    s += "| " + spec.label + " |";
    for (const auto& c : cols) {
      auto row = shown.find(m);
      if (row == shown.end() || !row->second.count(c)) {
        s += " - |";
        continue;
      }
      const Agg& g = row->second.at(c);
      const auto [lo, hi] = wilson_interval(g.successes, g.episodes);
      const bool b = g.rate() >= best[c] - 1e-12;
      std::snprintf(buf, sizeof buf, " %s%.2f%s [%.2f, %.2f] |", b ? "**" : "", g.rate(), b ? "**" : "", lo, hi);
      s += buf;
    }
    s += "\n";
  }
  s += "\nRates: the mean over the qualities (" + std::to_string(cfg.data.size()) + ") and training seeds (" +
       std::to_string(cfg.seeds.size()) + ") of each cell's success rate (" + std::to_string(cfg.eval.episodes) +
       " episodes of at most " + std::to_string(cfg.eval.max_steps) +
       " steps, proprioception only); brackets: the 95% Wilson interval of the pooled episodes; avg: the mean "
       "over the tasks.\n";
  return s + parameters_markdown(cfg, cells);
}

// The equal budgets: each row's policy size against RoLD's (its cells' "parameters":
// every tensor of the policy's checkpoint; RoLD's includes its ATA, whose encoder does not
// run at inference). Rows more than 10% from RoLD's are marked.
std::string parameters_markdown(const ExperimentConfig& cfg, const std::vector<json>& cells) {
  std::map<std::string, int64_t> params;
  for (const auto& c : cells)
    if (c.contains("parameters")) params[c.value("row", "")] = std::max(params[c.value("row", "")], c["parameters"].get<int64_t>());
  if (params.empty()) return "";
  const int64_t rold = params.count("rold") ? params["rold"] : 0;
  std::string s = "\n| method | parameters | of RoLD's |\n|---|---|---|\n";
  char buf[128];
  for (const auto& m : cfg.methods) {
    auto it = params.find(m);
    if (it == params.end()) continue;
    const double r = rold > 0 ? double(it->second) / double(rold) : 0;
    if (rold > 0)
      std::snprintf(buf, sizeof buf, " %.2f M | %.2f%s |\n", it->second / 1e6, r, std::abs(r - 1) > 0.1 ? " (unequal)" : "");
    else
      std::snprintf(buf, sizeof buf, " %.2f M | - |\n", it->second / 1e6);
    s += "| " + find_method(m).value().label + " |" + buf;
  }
  return s + "\nParameters: every tensor of the policy's checkpoint (RoLD's includes its ATA, whose encoder does "
             "not run at inference); \"(unequal)\": more than 10% from RoLD's.\n";
}

Status write_plots(const ExperimentConfig& cfg, const std::vector<json>& cells, const std::string& dir) {
  std::vector<std::string> cols = cfg.tasks;
  cols.push_back("avg");
  const auto shown = shown_rows(cfg, cells);
  if (shown.empty()) return Status::ok_status();
  const double nan = std::nan("");
  auto cell_of = [&](const std::string& row, const std::string& col) -> const Agg* {
    auto r = shown.find(row);
    if (r == shown.end()) return nullptr;
    auto c = r->second.find(col);
    return c == r->second.end() ? nullptr : &c->second;
  };
  // table.png: every row's rates with their pooled Wilson intervals.
  std::vector<tsne::BarSeries> rates;
  for (const auto& m : cfg.methods) {
    tsne::BarSeries b{find_method(m).value().label, {}, {}, {}};
    for (const auto& c : cols) {
      const Agg* g = cell_of(m, c);
      const auto [lo, hi] = g ? wilson_interval(g->successes, g->episodes) : std::pair{nan, nan};
      b.values.push_back(g ? g->rate() : nan);
      b.lo.push_back(lo);
      b.hi.push_back(hi);
    }
    rates.push_back(std::move(b));
  }
  tsne::PlotOptions o;
  o.width = 1600;
  o.height = 800;
  o.title =
      cfg.name + ": success rate per task (" + std::to_string(cfg.eval.episodes) + " episodes per cell, 95% Wilson)";
  ROLD_RETURN_IF_ERROR(tsne::write_bars_png(dir + "/table.png", cols, rates, 0.0, 1.0, o));
  // pretrain_gain.png (the paper's Figure 3): pre-trained minus from-scratch, per method.
  std::vector<tsne::BarSeries> gains;
  for (const auto& m : cfg.methods) {
    const MethodSpec spec = find_method(m).value();
    if (!spec.pretrained) continue;
    const std::string scratch = spec.method + "_scratch";
    if (!find_method(scratch).ok() || std::find(cfg.methods.begin(), cfg.methods.end(), scratch) == cfg.methods.end())
      continue;
    tsne::BarSeries b{spec.label, {}, {}, {}};
    bool any = false;
    for (const auto& c : cols) {
      const Agg *p = cell_of(m, c), *q = cell_of(scratch, c);
      b.values.push_back(p && q ? p->rate() - q->rate() : nan);
      any |= p && q;
    }
    if (any) gains.push_back(std::move(b));
  }
  if (gains.empty()) return Status::ok_status();
  o.title = cfg.name + ": success gain from pre-training (pre-trained minus from scratch)";
  return tsne::write_bars_png(dir + "/pretrain_gain.png", cols, gains, -1.0, 1.0, o);
}

std::string speed_markdown(const ExperimentConfig& cfg, const std::vector<json>& runs) {
  std::string s = "| sampler | DP s/chunk | DP success | RoLD s/chunk | RoLD success |\n|---|---|---|---|---|\n";
  char buf[64];
  for (const auto& sp : cfg.speed.samplers) {
    s += "| " + sp + " |";
    for (const char* m : {"dp", "rold"}) {
      const json* r = nullptr;
      for (const auto& j : runs)
        if (j.value("sampler", "") == sp && j.value("row", "") == m) r = &j;
      if (!r) {
        s += " - | - |";
        continue;
      }
      std::snprintf(buf, sizeof buf, " %.4f | %d/%d |", r->value("ms_per_chunk", 0.0) / 1000, r->value("successes", 0),
                    r->value("episodes", 0));
      s += buf;
    }
    s += "\n";
  }
  s += "\nThe policies of " + cfg.speed.task + " " + cfg.speed.data + ", seed " + std::to_string(cfg.seeds.front()) +
       "; " + std::to_string(cfg.speed.episodes) +
       " episodes each; seconds per chunk: the median wall time of one policy call (DP samples the " +
       "action chunk, RoLD the latent and decodes it), one thread.\n";
  return s;
}

}  // namespace rold::experiment
