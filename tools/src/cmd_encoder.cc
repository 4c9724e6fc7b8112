// `rold encoder train` and `rold encoder probe`: flags over trainer/encoder_train.h and
// trainer/encoder_probe.h.
#include <cstdio>
#include <sstream>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "rold/trainer/encoder_probe.h"
#include "rold/trainer/encoder_train.h"

namespace rold::tools {
namespace {

std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  std::string part;
  while (std::getline(in, part, ','))
    if (!part.empty()) out.push_back(part);
  return out;
}

int run_encoder_train(const trainer::EncoderTrainOptions& opt_in, const std::string& objective, bool quiet) {
  trainer::EncoderTrainOptions opt = opt_in;
  auto obj = trainer::parse_encoder_objective(objective);
  if (!obj.ok()) return report_failure("encoder train", obj.status());
  opt.objective = obj.value();
  StopSignals signals;
  opt.stop = signals.flag();
  auto r = trainer::train_image_encoder(opt, [quiet](const std::string& s) {
    if (!quiet) std::fprintf(stderr, "%s\n", s.c_str());
  });
  if (!r.ok()) return report_failure("encoder train", r.status());
  const auto& res = r.value();
  nlohmann::json j = {{"finished", res.finished}, {"step", res.step},       {"loss", res.loss},
                      {"frames", res.frames},     {"seconds", res.seconds}, {"resumed_from", res.resumed_from},
                      {"output", res.finished ? opt.output : ""}};
  std::printf("%s\n", j.dump().c_str());
  if (!res.finished)
    std::fprintf(stderr, "rold encoder train: stopped at step %lld; run the same command to resume\n",
                 static_cast<long long>(res.step));
  return kExitOk;
}

}  // namespace

void add_encoder_command(CLI::App& root, Action* action) {
  CLI::App* enc = root.add_subcommand("encoder", "Train a self-supervised image encoder on shards, probe features");
  enc->require_subcommand(1);

  struct TrainFlags {
    trainer::EncoderTrainOptions o;
    std::string subsets, objective = "autoencoder";
    bool quiet = false;
  };
  auto t = std::make_shared<TrainFlags>();
  CLI::App* tr = enc->add_subcommand(
      "train", "Train the spatial-softmax image encoder (image_encoder: trained:PATH) on a shard set's stored JPEGs");
  tr->add_option("--shards", t->o.shards, "Shard set root (its frames are the training data)")->required();
  tr->add_option("--subsets", t->subsets, "Comma-separated subsets (default: every subset with episodes)");
  tr->add_option("--view", t->o.view, "A view name, or all")->capture_default_str();
  tr->add_option("--output", t->o.output, "The encoder's .safetensors (state kept in OUTPUT.run/)")->required();
  tr->add_option("--objective", t->objective, "autoencoder (deep spatial autoencoder) or tcn (time-contrastive + "
                                              "language alignment)")
      ->capture_default_str();
  tr->add_option("--steps", t->o.steps, "Optimizer steps")->capture_default_str();
  tr->add_option("--batch", t->o.batch, "Images per step (tcn: 3 per anchor)")->capture_default_str();
  tr->add_option("--lr", t->o.lr, "Peak learning rate (Adam; 50 warm-up steps, cosine to lr/10)")
      ->capture_default_str();
  tr->add_option("--seed", t->o.seed, "Seed of the weights and the batches")->capture_default_str();
  tr->add_option("--threads", t->o.threads, "Threads (the batch split into slices; part of the run's identity)")
      ->capture_default_str();
  tr->add_option("--image-size", t->o.arch.input, "Side of the encoder's RGB input")->capture_default_str();
  tr->add_option("--keypoints", t->o.arch.keypoints, "Spatial-softmax keypoints K")->capture_default_str();
  tr->add_option("--max-frames-per-episode", t->o.max_frames_per_episode, "Keep at most this many frames of each "
                                                                         "episode and view (0: all)")
      ->capture_default_str();
  tr->add_option("--checkpoint-every", t->o.checkpoint_every, "Steps between checkpoints")->capture_default_str();
  tr->add_option("--stop-after", t->o.stop_after, "Checkpoint and stop after this step (for resume tests)");
  tr->add_flag("--quiet", t->quiet, "No progress lines");
  tr->footer(
      "Output: 2K keypoints (x, y) + 4x4 pooled maps of K channels (K=16: 288 floats).\n"
      "SIGTERM/SIGINT write a checkpoint; the same command continues and ends with the same\n"
      "weights as a run that never stopped. The last line is JSON with the loss.");
  tr->callback([t, action] {
    *action = [t]() -> int {
      t->o.subsets = split_commas(t->subsets);
      return run_encoder_train(t->o, t->objective, t->quiet);
    };
  });

  struct ProbeFlags {
    std::string shards, subset, view = "all";
    std::vector<std::string> targets;
    trainer::ProbeOptions o;
    bool json = false;
  };
  auto p = std::make_shared<ProbeFlags>();
  CLI::App* pr = enc->add_subcommand(
      "probe", "Ridge probe: R^2 of stored state dims from stored image features on held-out episodes");
  pr->add_option("--shards", p->shards, "Shard set root")->required();
  pr->add_option("--subset", p->subset, "Subset")->required();
  pr->add_option("--target", p->targets, "state[:FROM:TO] (dims of the stored state vector), repeatable")
      ->required();
  pr->add_option("--view", p->view, "A view, or all (concatenated in name order)")->capture_default_str();
  pr->add_option("--holdout", p->o.holdout, "Share of episodes held out")->capture_default_str();
  pr->add_option("--seed", p->o.seed, "Seed of the episode split")->capture_default_str();
  pr->add_flag("--json", p->json, "One JSON object instead of text");
  pr->callback([p, action] {
    *action = [p]() -> int {
      std::vector<trainer::ProbeTarget> targets;
      for (const auto& s : p->targets) {
        auto t = trainer::parse_probe_target(s);
        if (!t.ok()) return report_failure("encoder probe", t.status());
        targets.push_back(t.value());
      }
      auto d = trainer::load_probe_data(p->shards, p->subset, p->view, targets);
      if (!d.ok()) return report_failure("encoder probe", d.status());
      auto r = trainer::ridge_probe(d.value(), p->o);
      if (!r.ok()) return report_failure("encoder probe", r.status());
      const auto& res = r.value();
      const auto& names = d.value().target_names;
      if (p->json) {
        nlohmann::json j = {{"subset", p->subset},
                            {"view", p->view},
                            {"features", d.value().features},
                            {"lambda", res.lambda},
                            {"validation_r2", res.validation_r2},
                            {"train_episodes", res.train_episodes},
                            {"test_episodes", res.test_episodes},
                            {"train_frames", res.train_frames},
                            {"test_frames", res.test_frames}};
        nlohmann::json r2 = nlohmann::json::object();
        for (size_t i = 0; i < names.size(); ++i) r2[names[i]] = res.r2[i];
        j["r2"] = r2;
        std::printf("%s\n", j.dump().c_str());
      } else {
        std::printf("probe %s view %s: %lld features, %lld/%lld train/test episodes (%lld/%lld frames), lambda %g\n",
                    p->subset.c_str(), p->view.c_str(), static_cast<long long>(d.value().features),
                    static_cast<long long>(res.train_episodes), static_cast<long long>(res.test_episodes),
                    static_cast<long long>(res.train_frames), static_cast<long long>(res.test_frames), res.lambda);
        for (size_t i = 0; i < names.size(); ++i) std::printf("  %-10s R^2 %.4f\n", names[i].c_str(), res.r2[i]);
      }
      return kExitOk;
    };
  });
}

}  // namespace rold::tools
