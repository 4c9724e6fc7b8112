// The horizon study's latents (experiment.h): one policy's autoencoder over the study's
// downstream windows, the t-SNE of them coloured by skill, and how well they cluster by
// skill; and horizon.md.
#include <cstdio>
#include <map>

#include "rold/experiment/experiment.h"
#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/checkpoint_dir.h"
#include "rold/trainer/data.h"
#include "rold/tsne/latents_csv.h"
#include "rold/tsne/plot.h"
#include "rold/tsne/tsne.h"

namespace rold::experiment {
using nlohmann::json;

double knn_label_agreement(const std::vector<float>& z, size_t n, size_t dim, const std::vector<std::string>& labels,
                           size_t k, int threads) {
  if (n <= k || labels.size() != n) return 0;
  const tsne::Neighbours nb = tsne::nearest_neighbours(z, n, dim, k, threads);
  size_t same = 0;
  for (size_t i = 0; i < n; ++i)
    for (size_t j = 0; j < k; ++j) same += labels[static_cast<size_t>(nb.index[i * k + j])] == labels[i];
  return double(same) / double(n * k);
}

Result<json> horizon_latents(const HorizonLatentsRequest& r) {
  ROLD_ASSIGN_OR_RETURN(std::string path, trainer::resolve_model_path(r.policy));
  ROLD_ASSIGN_OR_RETURN(auto model, trainer::load_model(path));
  const trainer::ModelConfig& mc = model->config();
  if (!trainer::is_lpg(mc.kind) && !trainer::is_autoencoder(mc.kind))
    return invalid_argument(r.policy + ": a " + std::string(trainer::model_kind_name(mc.kind)) +
                            " model has no action autoencoder to draw latents from");
  if (mc.h != r.h) return invalid_argument(r.policy + ": trained at h = " + std::to_string(mc.h) + ", not " +
                                           std::to_string(r.h));
  trainer::WindowOptions wo;
  wo.shards = {r.shards};
  wo.horizon = r.h;
  wo.subsets = r.subsets;
  wo.use_state = true;
  wo.all_views = mc.n_img > 1;  // a policy fine-tuned on every view reads them all (data.all_views)
  wo.seed = 7;  // the same windows' starts for every policy of one h
  ROLD_ASSIGN_OR_RETURN(auto sampler, trainer::WindowSampler::open(wo));
  if (!mc.obs_agnostic && (sampler->views_per_sample() != mc.n_img || sampler->feature_dim() != mc.F))
    return invalid_argument(r.policy + ": reads " + std::to_string(mc.n_img) + " image feature(s) of " +
                            std::to_string(mc.F) + " values, and " + r.shards + " gives " +
                            std::to_string(sampler->views_per_sample()) + " of " +
                            std::to_string(sampler->feature_dim()));
  trainer::Batch b;
  ROLD_RETURN_IF_ERROR(sampler->next(r.windows, &b));
  trainer::Inputs<float> in = b.inputs();
  std::vector<float> lang_zero;
  if (b.T == 0) {  // no embedding in the shards: as the sampler feeds the model
    lang_zero.assign(size_t(b.B) * mc.T, 0.f);
    in.lang = lang_zero.data();
  }
  if (mc.obs_agnostic) in.img = in.state = nullptr;
  const size_t n = static_cast<size_t>(b.B), dz = static_cast<size_t>(mc.dz);
  std::vector<float> z(n * dz), logvar(n * dz);
  if (trainer::is_lpg(mc.kind))
    model->lpg_encode(in, z.data());
  else
    model->ata_encode(in, z.data(), logvar.data());

  tsne::LatentsTable t;
  t.dim = dz;
  t.z = z;
  std::map<std::string, int> skills;
  for (size_t i = 0; i < n; ++i) {
    t.subset.push_back(sampler->subsets()[b.subset[i]].name);
    t.skill.push_back(b.skill[i]);
    t.episode.push_back(b.episode[i]);
    t.step.push_back(static_cast<uint32_t>(b.start[i]));
    t.instruction.push_back(b.instruction[i]);
    ++skills[t.skill.back()];
  }
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(r.prefix + ".csv", tsne::format_latents_csv(t)));
  tsne::TsneOptions to;
  to.seed = 1;
  to.threads = r.threads;
  to.perplexity = std::min(30.0, double(n - 1) / 3.0);
  ROLD_ASSIGN_OR_RETURN(tsne::TsneResult ts, tsne::run_tsne(z, n, dz, to));
  tsne::PlotOptions po;
  po.width = 900;
  po.height = 700;
  po.title = "h = " + std::to_string(r.h) + ": " + std::to_string(n) + " latents by skill";
  for (const auto& [skill, count] : skills) po.label_order.push_back(skill);  // one colour per skill in every h
  ROLD_RETURN_IF_ERROR(tsne::write_scatter_png(r.prefix + ".png", ts.y, t.skill, po));
  return json{{"h", r.h},
              {"windows", n},
              {"skills", skills},
              {"knn_skill_agreement", knn_label_agreement(z, n, dz, t.skill, 10, r.threads)},
              {"tsne_kl", ts.kl},
              {"policy", r.policy_name},
              {"fingerprint", r.fingerprint}};
}

std::string horizon_markdown(const ExperimentConfig& cfg, const std::vector<json>& cells,
                             const std::vector<json>& latents) {
  const HorizonSettings& hs = cfg.horizon_study;
  std::string s = "| h |";
  for (const auto& t : hs.tasks) s += " " + t + " |";
  s += " avg | latents: 10-NN same skill |\n|---|";
  for (size_t i = 0; i < hs.tasks.size() + 2; ++i) s += "---|";
  s += "\n";
  char buf[96];
  for (int h : hs.horizons) {
    s += "| " + std::to_string(h) + " |";
    double sum = 0;
    int k = 0, n = 0, found = 0;
    for (const auto& t : hs.tasks) {
      const json* c = nullptr;
      for (const auto& j : cells)
        if (j.value("horizon", cfg.horizon) == h && j.value("task", "") == t) c = &j;
      if (!c) {
        s += " - |";
        continue;
      }
      const int ck = c->value("successes", 0), cn = c->value("episodes", 0);
      const auto [lo, hi] = wilson_interval(ck, cn);
      std::snprintf(buf, sizeof buf, " %.2f [%.2f, %.2f] |", c->value("success_rate", 0.0), lo, hi);
      s += buf;
      sum += c->value("success_rate", 0.0);
      k += ck;
      n += cn;
      ++found;
    }
    if (found == static_cast<int>(hs.tasks.size()) && found > 0) {
      const auto [lo, hi] = wilson_interval(k, n);
      std::snprintf(buf, sizeof buf, " %.2f [%.2f, %.2f] |", sum / found, lo, hi);
      s += buf;
    } else {
      s += " - |";
    }
    const json* l = nullptr;
    for (const auto& j : latents)
      if (j.value("h", 0) == h) l = &j;
    if (l) {
      std::snprintf(buf, sizeof buf, " %.3f (%d) |", l->value("knn_skill_agreement", 0.0), l->value("windows", 0));
      s += buf;
    } else {
      s += " - |";
    }
    s += "\n";
  }
  s += "\n";  // (not "\n" + label: GCC 12 warns falsely of an overlapping copy there)
  s += find_method(hs.method).value().label + ", " + hs.data + ", seed " + std::to_string(cfg.seeds.front()) +
       ", pre-trained and fine-tuned at each h; rates of " + std::to_string(cfg.eval.episodes) +
       " episodes (95% Wilson intervals; avg: the mean over the tasks, its interval of the pooled episodes). "
       "Latents: the policy's autoencoder over windows of the tasks' demonstrations; the last column is the share "
       "of each latent's 10 nearest neighbours (in z) that have its skill, the number of latents in brackets. "
       "The t-SNE per h: horizon_tsne.png.\n";
  return s;
}

}  // namespace rold::experiment
