// `rold synth`: a shard set of generated episodes (real JPEG images drawn with OpenCV) whose
// every value encodes its episode, step and dimension, verified and summarized. For tests,
// benchmarks and a first look at the format; `rold demo` runs the main job.
#include <cstdio>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "commands.h"
#include "rold/shards/reader.h"
#include "rold/shards/synthetic.h"
#include "rold/shards/verify.h"
#include "rold/shards/writer.h"

namespace rold::tools {
namespace {

struct SynthFlags {
  std::string output = "rold-synth";
  int episodes = 200;
  bool force = false;
};

// A 128x128 JPEG showing the episode, view and step: a moving block on a table.
std::string synth_image(uint64_t episode, int view, int64_t step) {
  cv::Mat img(128, 128, CV_8UC3, cv::Scalar(200 - 40 * view, 180, 150));
  int x = static_cast<int>(16 + (step * 3 + episode * 11) % 96);
  cv::rectangle(img, {x, 70}, {x + 20, 90}, cv::Scalar(40, 40, 220), cv::FILLED);
  cv::putText(img, "e" + std::to_string(episode) + " t" + std::to_string(step), {4, 16}, cv::FONT_HERSHEY_PLAIN, 1.0,
              cv::Scalar(0, 0, 0));
  std::vector<uchar> buf;
  cv::imencode(".jpg", img, buf, {cv::IMWRITE_JPEG_QUALITY, 90});
  return std::string(buf.begin(), buf.end());
}

int run_synth(const SynthFlags& f) {
  namespace fs = std::filesystem;
  const std::string root = f.output + "/shards";
  if (fs::exists(root + "/manifest.json")) {
    if (!f.force)
      return report_failure("synth", Status(StatusCode::kAlreadyExists, "output exists; pass --force to replace it").at_file(root));
    fs::remove_all(root);
  }
  std::printf("rold synth: writing %d generated episodes to %s\n", f.episodes, root.c_str());
  auto writer = shards::ShardSetWriter::create(root);
  if (!writer.ok()) return report_failure("synth", writer.status());
  const char* const subsets[] = {"demo_pick_place", "demo_drawer", "demo_push"};
  shards::Episode e;
  for (int i = 0; i < f.episodes; ++i) {
    shards::SyntheticOptions so;
    so.subset = subsets[i % 3];
    so.image_encoder = synth_image;
    shards::make_synthetic_episode(static_cast<uint64_t>(i), so, &e);
    if (Status s = (*writer)->add(e); !s.ok()) return report_failure("synth", s);
  }
  for (const char* s : subsets)
    (*writer)->set_section(s, "provenance", {{"generator", "rold synth (synthetic episodes)"}});
  if (Status s = (*writer)->finish(); !s.ok()) return report_failure("synth", s);

  shards::VerifyReport r = shards::verify_shard_set(root);
  if (!r.ok()) return report_failure("synth", data_loss(r.problems[0].to_string()));
  std::printf("rold synth: verified %llu episodes in %llu shards\n\n", static_cast<unsigned long long>(r.episodes_checked),
              static_cast<unsigned long long>(r.shards_checked));
  auto set = shards::ShardSet::open(root);
  if (!set.ok()) return report_failure("synth", set.status());
  for (const auto& [name, info] : (*set)->manifest().subsets)
    std::printf("  %-18s %5llu episodes %7llu steps %9.1f KiB\n", name.c_str(),
                static_cast<unsigned long long>(info.episodes), static_cast<unsigned long long>(info.steps),
                info.bytes / 1024.0);
  std::printf("\nrold synth: done. Look closer with:\n  rold inspect %s\n  rold inspect %s --episode 0\n  rold verify %s\n",
              root.c_str(), root.c_str(), root.c_str());
  return kExitOk;
}

}  // namespace

void add_synth_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<SynthFlags>();
  CLI::App* c = root.add_subcommand("synth", "Write a shard set of synthetic episodes (tests, benchmarks, a first look at the format)");
  c->add_option("-o,--output", f->output, "Output directory");
  c->add_option("--episodes", f->episodes, "Episodes to generate")->check(CLI::PositiveNumber);
  c->add_flag("--force", f->force, "Replace an existing output");
  c->callback([f, action] { *action = [f] { return run_synth(*f); }; });
}

}  // namespace rold::tools
