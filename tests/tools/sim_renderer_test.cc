// Offscreen rendering gives images of the requested size that show the scene (not a blank
// or constant frame), and cameras see different things. Frames are also written as PNG
// under $TMPDIR/rold_sim_frames for a human look.
#include <cstdlib>
#include <filesystem>
#include <set>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "rold/sim/env.h"
#include "rold/sim/scene.h"

namespace rold::sim {
namespace {

double stddev(const Image& im) {
  double s = 0, s2 = 0;
  for (uint8_t v : im.rgb) s += v, s2 += static_cast<double>(v) * v;
  const double n = static_cast<double>(im.rgb.size());
  return std::sqrt(std::max(0.0, s2 / n - (s / n) * (s / n)));
}

size_t distinct_colors(const Image& im) {
  std::set<int> c;
  for (size_t i = 0; i + 2 < im.rgb.size(); i += 3) c.insert((im.rgb[i] >> 3) << 10 | (im.rgb[i + 1] >> 3) << 5 | (im.rgb[i + 2] >> 3));
  return c.size();
}

void save(const Image& im, const std::string& name) {
  const char* tmp = std::getenv("TMPDIR");
  const std::string dir = std::string(tmp ? tmp : "/tmp") + "/rold_sim_frames";
  std::filesystem::create_directories(dir);
  cv::Mat rgb(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.rgb.data())), bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  cv::imwrite(dir + "/" + name + ".png", bgr);
}

TEST(SimRenderer, ImagesHaveTheRequestedSizesAndShowTheScene) {
  EnvConfig cfg;
  cfg.embodiment = "sim_panda";
  cfg.task = TaskFamily::kPickPlace;
  cfg.action = default_action_spec(*find_embodiment("sim_panda").value());
  cfg.cameras = {{CameraMount::kFront, 128, 128}, {CameraMount::kWrist, 150, 200}, {CameraMount::kSide, 256, 320}};
  auto env = Env::create(cfg);
  ASSERT_TRUE(env.ok()) << env.status().to_string();
  auto o = (*env)->reset(11);
  ASSERT_TRUE(o.ok());
  ASSERT_EQ(o->images.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    const Image& im = o->images[i];
    EXPECT_EQ(im.height, cfg.cameras[i].height);
    EXPECT_EQ(im.width, cfg.cameras[i].width);
    EXPECT_EQ(im.rgb.size(), static_cast<size_t>(im.height * im.width * 3));
    EXPECT_GT(stddev(im), 10.0) << "camera " << i << " is nearly constant";
    EXPECT_GT(distinct_colors(im), 12u) << "camera " << i;  // flat shading: ~25 colours at 5 bits
    save(im, std::string("pick_place_") + camera_name(cfg.cameras[i].mount));
  }
  // A red-ish object is visible from the front camera: some pixels are strongly red, green
  // or blue (the blocks) against the brown table.
  int saturated = 0;
  const Image& front = o->images[0];
  for (size_t i = 0; i + 2 < front.rgb.size(); i += 3) {
    const int r = front.rgb[i], g = front.rgb[i + 1], b = front.rgb[i + 2];
    if (std::max({r, g, b}) - std::min({r, g, b}) > 90) ++saturated;
  }
  EXPECT_GT(saturated, 10);
  // Moving the robot changes the wrist image; the rendering is deterministic.
  std::vector<float> a = {0.02f, 0.02f, -0.02f, 0, 0, 0.1f, -1};
  auto o2 = (*env)->step(a);
  ASSERT_TRUE(o2.ok());
  EXPECT_NE(o2->images[1].rgb, o->images[1].rgb);
  auto o3 = (*env)->reset(11);
  ASSERT_TRUE(o3.ok());
  for (size_t i = 0; i < 3; ++i) EXPECT_EQ(o3->images[i].rgb, o->images[i].rgb) << "camera " << i;
}

// advance() is step() without the frame: two Envs driven by the same actions, one observing
// every step and one only every fourth, see the same images and state where both look.
TEST(SimRenderer, AdvanceSkipsTheFrameButNotThePhysics) {
  EnvConfig cfg;
  cfg.task = TaskFamily::kLift;
  cfg.action = default_action_spec(*find_embodiment("sim_panda").value());
  cfg.cameras = {{CameraMount::kFront, 96, 96}};
  auto every = Env::create(cfg), sparse = Env::create(cfg);
  ASSERT_TRUE(every.ok() && sparse.ok());
  ASSERT_TRUE((*every)->reset(5).ok() && (*sparse)->reset(5).ok());
  Rng rng(3);
  for (int t = 1; t <= 12; ++t) {
    const std::vector<float> a = (*every)->expert_action(ExpertNoise{}, rng, nullptr);
    auto o = (*every)->step(a);
    ASSERT_TRUE(o.ok());
    ASSERT_TRUE((*sparse)->advance(a).ok());
    if (t % 4) continue;
    auto s = (*sparse)->observe();
    ASSERT_TRUE(s.ok());
    EXPECT_EQ(s->images[0].rgb, o->images[0].rgb) << "step " << t;
    EXPECT_EQ(s->low_dim, o->low_dim) << "step " << t;
  }
  EXPECT_EQ((*every)->frames_rendered(), 13);
  EXPECT_EQ((*sparse)->frames_rendered(), 1 + 3);
  EXPECT_EQ((*sparse)->physics_steps(), (*every)->physics_steps());
}

TEST(SimRenderer, EveryEmbodimentRendersItsCameras) {
  for (const auto& e : embodiments()) {
    EnvConfig cfg;
    cfg.embodiment = e.name;
    cfg.action = default_action_spec(e);
    cfg.task = e.control == ControlKind::kWheeledBase ? TaskFamily::kNavigate
               : e.control == ControlKind::kBimanual ? TaskFamily::kBimanualLift
               : e.control == ControlKind::kPlanarPusher ? TaskFamily::kPush
                                                         : TaskFamily::kOpenDrawer;
    for (auto m : e.cameras) cfg.cameras.push_back({m, 96, 128});
    auto env = Env::create(cfg);
    ASSERT_TRUE(env.ok()) << e.name << ": " << env.status().to_string();
    auto o = (*env)->reset(2);
    ASSERT_TRUE(o.ok());
    for (size_t i = 0; i < o->images.size(); ++i) {
      EXPECT_GT(stddev(o->images[i]), 8.0) << e.name << " camera " << camera_name(e.cameras[i]);
      save(o->images[i], e.name + "_" + camera_name(e.cameras[i]));
    }
  }
}

TEST(SimRenderer, RejectsAMissingCamera) {
  EnvConfig cfg;
  cfg.embodiment = "sim_pusher";
  cfg.task = TaskFamily::kPush;
  cfg.action = default_action_spec(*find_embodiment("sim_pusher").value());
  cfg.cameras = {{CameraMount::kWrist, 64, 64}};  // a pusher has no wrist
  EXPECT_FALSE(Env::create(cfg).ok());
}

}  // namespace
}  // namespace rold::sim
