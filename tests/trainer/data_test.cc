// trainer/src/data.cc: the window sampler on small synthetic shard sets whose action values
// encode (episode, step, dimension) (shards/synthetic.h: action = (id % 1000) * 1000 + t +
// 0.125 d, feature[0] = t + 256 view, state = -action, embedding = id + 0.5 (k % 2)), so every
// window is checked by arithmetic.
#include "rold/trainer/data.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <thread>

#include "rold/normalize/encoder.h"
#include "rold/normalize/image.h"
#include "rold/normalize/observation.h"
#include "rold/normalize/sections.h"
#include "rold/normalize/stats.h"
#include "rold/shards/reader.h"
#include "rold/shards/synthetic.h"
#include "rold/shards/writer.h"
#include "shards/testing.h"

namespace rold::trainer {
namespace {

namespace fs = std::filesystem;

using shards::testing::ScratchDir;

struct SubsetSpec {
  std::string name;
  int episodes = 20;
  int min_steps = 5, max_steps = 12;
  int F = 4, views = 2, E = 2, S = 3;
  std::string norm = "downstream";  // "downstream" (identity), "pretrain", "" (no section)
  bool excluded = false;
};

nlohmann::json normalization_json(const std::string& mode) {
  normalize::Normalization n;
  n.mode = mode;
  for (int d = 0; d < 7; ++d) {
    // pretrain: dims 0..4 real on [0, 50000]; 5, 6 absent.
    n.dims[d].real = mode == "downstream" || d < 5;
    n.dims[d].low = 0;
    n.dims[d].high = 50000;
  }
  return n.to_json();
}

Status write_set(const std::string& root, const std::vector<SubsetSpec>& specs, uint64_t shard_bytes = 4096) {
  shards::WriterOptions wo;
  wo.target_shard_bytes = shard_bytes;
  auto w = shards::ShardSetWriter::create(root, wo);
  if (!w.ok()) return w.status();
  shards::Episode e;
  for (const auto& s : specs) {
    shards::SyntheticOptions o;
    o.subset = s.name;
    o.min_steps = s.min_steps;
    o.max_steps = s.max_steps;
    o.views = s.views;
    o.images = false;
    o.feature_dim = s.F;
    o.state_dim = s.S;
    o.language_embedding_dim = s.E;
    for (int i = 0; i < s.episodes; ++i) {
      shards::make_synthetic_episode(static_cast<uint64_t>(i), o, &e);
      ROLD_RETURN_IF_ERROR((*w)->add(e));
    }
    if (!s.norm.empty()) (*w)->set_section(s.name, "normalization", normalization_json(s.norm));
    if (s.excluded)
      (*w)->set_section(s.name, "filter_report",
                        {{"excluded", true}, {"exclude_kind", "navigation"}, {"reason", "a mobile base, no arm"}});
  }
  return (*w)->finish();
}

std::unique_ptr<WindowSampler> open_ok(const WindowOptions& o) {
  auto s = WindowSampler::open(o);
  EXPECT_TRUE(s.ok()) << s.status().to_string();
  return s.ok() ? std::move(s).value() : nullptr;
}

// (episode id, step) of window row r's step j, from the action's dimension 0.
std::pair<int, int> decode(const Batch& b, int r, int j) {
  float v = b.actions[(size_t(r) * b.h + j) * b.A];
  int x = static_cast<int>(std::lround(v));
  return {x / 1000, x % 1000};
}

bool same(const Batch& a, const Batch& b) {
  return a.B == b.B && a.actions == b.actions && a.mask == b.mask && a.img == b.img && a.state == b.state &&
         a.lang == b.lang && a.subset == b.subset;
}

std::vector<Batch> take(WindowSampler& s, int n, int B) {
  std::vector<Batch> out(n);
  for (auto& b : out) {
    Status st = s.next(B, &b);
    EXPECT_TRUE(st.ok()) << st.to_string();
  }
  return out;
}

class DataTest : public ::testing::Test {
 protected:
  WindowOptions options(int horizon = 4) {
    WindowOptions o;
    o.shards = {dir_.path()};
    o.horizon = horizon;
    o.block_episodes = 4;
    o.windows_per_episode = 4;
    o.val_fraction = 0.2;
    return o;
  }
  ScratchDir dir_;
};

TEST_F(DataTest, SameSeedSameStreamOtherSeedOther) {
  ASSERT_TRUE(write_set(dir_.path(), {{"alpha"}, {"beta"}}).ok());
  auto a = open_ok(options()), b = open_ok(options());
  WindowOptions o = options();
  o.seed = 2;
  auto c = open_ok(o);
  ASSERT_TRUE(a && b && c);
  auto ra = take(*a, 5, 24), rb = take(*b, 5, 24), rc = take(*c, 5, 24);
  for (int i = 0; i < 5; ++i) EXPECT_TRUE(same(ra[i], rb[i])) << i;
  bool differs = false;
  for (int i = 0; i < 5; ++i) differs |= !same(ra[i], rc[i]);
  EXPECT_TRUE(differs);
  EXPECT_EQ(a->position().block, 5u * 24 / 16);
  EXPECT_EQ(a->position().offset, 5u * 24 % 16);
}

TEST_F(DataTest, SeekToPositionResumesExactly) {
  ASSERT_TRUE(write_set(dir_.path(), {{"alpha"}, {"beta"}}).ok());
  auto a = open_ok(options());
  ASSERT_TRUE(a);
  take(*a, 3, 13);
  SamplerPosition p = a->position();
  auto ref = take(*a, 4, 13);
  // Through JSON, as a checkpoint stores it, into a fresh sampler.
  auto pj = SamplerPosition::from_json(nlohmann::json::parse(p.to_json().dump()));
  ASSERT_TRUE(pj.ok());
  auto b = open_ok(options());
  ASSERT_TRUE(b);
  ASSERT_TRUE(b->seek(*pj).ok());
  auto got = take(*b, 4, 13);
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(same(ref[i], got[i])) << i;
  // Back on the same sampler, after it has prefetched further.
  ASSERT_TRUE(a->seek(p).ok());
  got = take(*a, 4, 13);
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(same(ref[i], got[i])) << i;
  EXPECT_FALSE(a->seek({0, 16}).ok());  // offset past the block
  EXPECT_FALSE(SamplerPosition::from_json({{"block", -1}, {"offset", 0}}).ok());
}

TEST_F(DataTest, PrefetchAndBatchSizeDoNotChangeTheStream) {
  ASSERT_TRUE(write_set(dir_.path(), {{"alpha"}, {"beta"}}).ok());
  auto a = open_ok(options()), b = open_ok(options());
  ASSERT_TRUE(a && b);
  Batch big;
  ASSERT_TRUE(a->next(100, &big).ok());
  for (int r = 0; r < 100; ++r) {
    if (r % 7 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(2));  // prefetch runs ahead
    if (r == 40) {
      ASSERT_TRUE(b->seek(b->position()).ok());  // drops what was prefetched
    }
    Batch one;
    ASSERT_TRUE(b->next(1, &one).ok());
    const size_t w = size_t(one.h) * one.A;
    EXPECT_TRUE(std::equal(one.actions.begin(), one.actions.end(), big.actions.begin() + r * w)) << r;
    EXPECT_TRUE(std::equal(one.mask.begin(), one.mask.end(), big.mask.begin() + r * w)) << r;
    EXPECT_TRUE(std::equal(one.img.begin(), one.img.end(), big.img.begin() + r * one.F)) << r;
    EXPECT_EQ(one.subset[0], big.subset[r]);
  }
}

TEST_F(DataTest, WindowsAreTheEpisodesValuesAndPadPastTheEnd) {
  // Every episode has 3 steps, shorter than the horizon of 8.
  ASSERT_TRUE(write_set(dir_.path(), {{.name = "short", .episodes = 12, .min_steps = 3, .max_steps = 3}}).ok());
  WindowOptions o = options(8);
  o.use_state = true;
  auto s = open_ok(o);
  ASSERT_TRUE(s);
  EXPECT_EQ(s->horizon(), 8);
  EXPECT_EQ(s->feature_dim(), 4);
  EXPECT_EQ(s->lang_dim(), 2);
  EXPECT_EQ(s->state_dim(), 3);
  Batch b;
  ASSERT_TRUE(s->next(64, &b).ok());
  std::set<int> views, starts;
  for (int r = 0; r < b.B; ++r) {
    auto [id, start] = decode(b, r, 0);
    ASSERT_GE(id, 0);
    ASSERT_LT(id, 12);
    ASSERT_LT(start, 3);
    starts.insert(start);
    // The row's labels name the same episode and step (episode k == id: written in order).
    EXPECT_EQ(b.episode[r], uint64_t(id));
    EXPECT_EQ(b.start[r], start);
    EXPECT_NE(b.instruction[r].find("(episode " + std::to_string(id) + " of short)"), std::string::npos)
        << b.instruction[r];
    const int real = 1 + id % 7;
    for (int j = 0; j < b.h; ++j) {
      const int t = std::min(start + j, 2);  // padded with the last action
      for (int d = 0; d < 7; ++d) {
        float want = d < real ? float(id * 1000 + t) + 0.125f * d : 0.f;
        EXPECT_EQ(b.actions[(size_t(r) * b.h + j) * 7 + d], want) << r << " " << j << " " << d;
        EXPECT_EQ(b.mask[(size_t(r) * b.h + j) * 7 + d], (start + j < 3 && d < real) ? 1.f : 0.f);
      }
    }
    // img: the first step's feature of one view (t + 256 view + 0.25 f).
    const float f0 = b.img[size_t(r) * 4];
    const int view = static_cast<int>(std::lround((f0 - start) / 256));
    EXPECT_EQ(f0, float(start + 256 * view));
    EXPECT_EQ(b.img[size_t(r) * 4 + 3], f0 + 0.75f);
    views.insert(view);
    EXPECT_EQ(b.state[size_t(r) * 3 + 1], -(float(id * 1000 + start) + 0.125f));
    EXPECT_EQ(b.lang[size_t(r) * 2 + 0], float(id));
    EXPECT_EQ(b.lang[size_t(r) * 2 + 1], float(id) + 0.5f);
  }
  EXPECT_EQ(views, (std::set<int>{0, 1}));
  EXPECT_EQ(starts, (std::set<int>{0, 1, 2}));
  Inputs<float> in = b.inputs();
  EXPECT_EQ(in.B, 64);
  EXPECT_EQ(in.state, b.state.data());
  EXPECT_EQ(in.lang, b.lang.data());
}

// all_views: every sample carries each view's feature of its first step, in key order (the
// model's n_img tokens), in training, validation and episode windows alike.
TEST_F(DataTest, AllViewsGivesEveryViewsFeatureInOrder) {
  ASSERT_TRUE(write_set(dir_.path(), {{.name = "a", .episodes = 12, .views = 3}, {.name = "b", .episodes = 8, .views = 3}}).ok());
  WindowOptions o = options();
  o.all_views = true;
  auto s = open_ok(o);
  ASSERT_TRUE(s);
  EXPECT_EQ(s->views_per_sample(), 3);
  Batch b;
  ASSERT_TRUE(s->next(32, &b).ok());
  EXPECT_EQ(b.V, 3);
  ASSERT_EQ(b.img.size(), size_t(32) * 3 * 4);
  auto check = [](const Batch& x) {
    for (int r = 0; r < x.B; ++r)
      for (int v = 0; v < 3; ++v) {  // the synthetic feature: t + 256 view + 0.25 f
        const float* f = &x.img[(size_t(r) * 3 + v) * 4];
        ASSERT_EQ(f[0], float(x.start[r] + 256 * v)) << r << " " << v;
        ASSERT_NEAR(f[3], f[0] + 0.75f, 0.5f);  // float16 steps are 0.5 above 512
      }
  };
  check(b);
  auto val = s->validation(16, 40);
  ASSERT_TRUE(val.ok()) << val.status().to_string();
  ASSERT_FALSE(val.value().empty());
  for (const auto& vb : val.value()) check(vb);
  Batch ep;
  ASSERT_TRUE(s->episode_windows(0, 0, &ep).ok());
  check(ep);
  EXPECT_EQ(s->describe()["options"]["all_views"], true);

  // Without it, one view at random: V = 1.
  auto one = open_ok(options());
  ASSERT_TRUE(one);
  EXPECT_EQ(one->views_per_sample(), 1);
}

// data.image_shift: a set whose views store 32x32 JPEGs (a pattern of episode, view and step)
// beside the synthetic features, with the ingest section of the built-in encoder.
Status write_jpeg_set(const std::string& root, bool jpegs, bool ingest_section = true, bool garbage = false) {
  auto w = shards::ShardSetWriter::create(root, {});
  if (!w.ok()) return w.status();
  shards::SyntheticOptions o;
  o.subset = "a";
  o.min_steps = 6;
  o.max_steps = 10;
  o.views = 2;
  o.images = jpegs;
  o.feature_dim = 512;
  o.state_dim = 3;
  o.language_embedding_dim = 0;
  o.image_encoder = [garbage](uint64_t id, int v, int64_t t) {
    if (garbage) return std::string("\xff\xd8 not the rest of a JPEG");
    cv::Mat img(32, 32, CV_8UC3);
    for (int y = 0; y < 32; ++y)
      for (int x = 0; x < 32; ++x)
        img.at<cv::Vec3b>(y, x) = cv::Vec3b(uint8_t((x * 7 + y * 3 + id * 11 + t * 5 + v * 50) % 256),
                                            uint8_t(x * 8), uint8_t((y * 8 + 40 * t) % 256));
    return normalize::encode_jpeg(img, 95).value();
  };
  shards::Episode e;
  for (int i = 0; i < 12; ++i) {
    shards::make_synthetic_episode(static_cast<uint64_t>(i), o, &e);
    ROLD_RETURN_IF_ERROR((*w)->add(e));
  }
  (*w)->set_section("a", "normalization", normalization_json("downstream"));
  if (ingest_section) {
    normalize::IngestSection ing;
    ing.image_encoder = normalize::make_builtin_image_encoder()->name();
    ing.image_size = 32;
    ing.complete = true;
    (*w)->set_section("a", normalize::IngestSection::kName, ing.to_json());
  }
  return (*w)->finish();
}

// Every training row's feature is the built-in encoder's on its own step's stored JPEG moved
// by some (dx, dy) in [-3, 3]^2, the shifts vary, the stream is a function of the seed and
// resumes exactly; validation and episode windows keep the stored features.
TEST_F(DataTest, ImageShiftEncodesTheShiftedStoredJpegsOfTrainingWindowsOnly) {
  ASSERT_TRUE(write_jpeg_set(dir_.path(), true).ok());
  WindowOptions o = options();
  o.all_views = true;
  o.image_shift = 3;
  auto s = open_ok(o);
  ASSERT_TRUE(s);
  EXPECT_EQ(s->describe()["options"]["image_shift"], 3);
  Batch b;
  ASSERT_TRUE(s->next(24, &b).ok());
  ASSERT_EQ(b.F, 512);
  ASSERT_EQ(b.V, 2);

  // The expected features, by the ingest's transform rebuilt here.
  normalize::ObservationSettings settings;
  settings.image_size = 32;
  settings.text_encoder = "source";
  auto tr = normalize::ObservationTransform::create(settings);
  ASSERT_TRUE(tr.ok()) << tr.status().to_string();
  auto sets = shards::ShardSet::open(dir_.path());
  ASSERT_TRUE(sets.ok());
  std::set<std::pair<int, int>> shifts;
  std::vector<float> want(512);
  shards::Episode e;
  for (int r = 0; r < b.B; ++r) {
    ASSERT_TRUE((*sets)->read_episode("a", b.episode[r], &e).ok());
    for (int v = 0; v < 2; ++v) {
      const float* got = &b.img[(size_t(r) * 2 + v) * 512];
      int found = 0;
      for (int dy = -3; dy <= 3; ++dy)
        for (int dx = -3; dx <= 3; ++dx) {
          normalize::SourceImage src;
          src.bytes = e.views[v].jpeg[b.start[r]];
          src.format = "jpeg";
          ASSERT_TRUE((*tr)->load_image(src).ok());
          if (dx != 0 || dy != 0) (*tr)->shift(dx, dy);
          ASSERT_TRUE((*tr)->feature(want.data()).ok());
          if (std::equal(want.begin(), want.end(), got)) ++found, shifts.insert({dx, dy});
        }
      ASSERT_EQ(found, 1) << "row " << r << " view " << v << ": one shift in [-3, 3]^2 gives its feature";
    }
  }
  EXPECT_GE(shifts.size(), 10u) << "48 windows' images drew " << shifts.size() << " distinct shifts";

  // The same seed, the same stream; seek resumes it.
  auto again = open_ok(o);
  ASSERT_TRUE(again);
  Batch b2, b3;
  ASSERT_TRUE(again->next(24, &b2).ok());
  EXPECT_EQ(b2.img, b.img);
  ASSERT_TRUE(again->next(5, &b2).ok());
  const SamplerPosition at = again->position();
  ASSERT_TRUE(again->next(7, &b2).ok());
  ASSERT_TRUE(again->seek(at).ok());
  ASSERT_TRUE(again->next(7, &b3).ok());
  EXPECT_EQ(b3.img, b2.img);

  // Validation and episode windows: the stored (synthetic) features, t + 256 view.
  auto stored = [](const Batch& x) {
    for (int r = 0; r < x.B; ++r)
      for (int v = 0; v < 2; ++v) ASSERT_EQ(x.img[(size_t(r) * 2 + v) * 512], float(x.start[r] + 256 * v)) << r;
  };
  auto val = s->validation(16, 20);
  ASSERT_TRUE(val.ok()) << val.status().to_string();
  ASSERT_FALSE(val.value().empty());
  for (const auto& vb : val.value()) stored(vb);
  Batch ep;
  ASSERT_TRUE(s->episode_windows(0, 0, &ep).ok());
  stored(ep);

  // Off (0), the stored features in training too.
  o.image_shift = 0;
  auto off = open_ok(o);
  ASSERT_TRUE(off);
  ASSERT_TRUE(off->next(8, &b).ok());
  stored(b);
  EXPECT_FALSE(off->describe()["options"].contains("image_shift"));
}

TEST_F(DataTest, ImageShiftNeedsTheJpegsAnEncoderAndAShiftBelowHalfTheImage) {
  auto refused = [&](const std::string& root, int shift, const std::string& what, const std::string& key) {
    WindowOptions o = options();
    o.shards = {root};
    o.image_shift = shift;
    auto s = WindowSampler::open(o);
    ASSERT_FALSE(s.ok()) << what;
    EXPECT_NE(s.status().message().find(what), std::string::npos) << s.status().to_string();
    EXPECT_EQ(s.status().key(), key) << s.status().to_string();
  };
  const std::string with = dir_.path() + "/with", without = dir_.path() + "/without", bare = dir_.path() + "/bare";
  ASSERT_TRUE(write_jpeg_set(with, true).ok());
  ASSERT_TRUE(write_jpeg_set(without, false).ok());
  ASSERT_TRUE(write_jpeg_set(bare, true, false).ok());
  refused(with, -1, "image_shift must be 0 (off) or a number of pixels, got -1", "data.image_shift");
  refused(with, 16, "data.image_shift 16 is not below half the 32-pixel stored image", "data.image_shift");
  refused(without, 2, "subset 'a': data.image_shift needs the stored JPEGs, and view 'image' has none",
          "steps/observation/image/jpeg");
  refused(bare, 2, "subset 'a': data.image_shift: no ingest section in the manifest", "data.image_shift");
  WindowOptions o = options();
  o.shards = {with};
  o.image_shift = 15;
  EXPECT_TRUE(open_ok(o));
  // A stored JPEG that does not decode: next() names the episode, view, step and key.
  const std::string bad = dir_.path() + "/bad";
  ASSERT_TRUE(write_jpeg_set(bad, true, true, true).ok());
  o.shards = {bad};
  auto s = open_ok(o);
  ASSERT_TRUE(s);
  Batch b;
  Status st = s->next(4, &b);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.code(), StatusCode::kDataError);
  EXPECT_NE(st.message().find("subset 'a' episode "), std::string::npos) << st.to_string();
  EXPECT_NE(st.message().find("' step "), std::string::npos) << st.to_string();
  EXPECT_EQ(st.key().rfind("steps/observation/", 0), 0u) << st.to_string();
}

TEST_F(DataTest, AllViewsNeedsTheSameNumberOfViews) {
  ASSERT_TRUE(write_set(dir_.path(), {{.name = "a", .views = 2}, {.name = "b", .views = 3}}).ok());
  WindowOptions o = options();
  o.all_views = true;
  auto s = WindowSampler::open(o);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().message().find("all_views: 3 views, subset 'a' has 2"), std::string::npos) << s.status().to_string();
}

TEST_F(DataTest, EpisodeWindowsAreEveryStartOfOneEpisode) {
  ASSERT_TRUE(write_set(dir_.path(), {{.name = "alpha", .episodes = 6}, {.name = "beta", .episodes = 6}}).ok());
  auto s = open_ok(options());
  ASSERT_TRUE(s);
  ASSERT_EQ(s->subsets().at(1).name, "beta");
  Batch b;
  ASSERT_TRUE(s->episode_windows(1, 4, &b).ok());
  ASSERT_GE(b.B, 5);
  for (int r = 0; r < b.B; ++r) {
    EXPECT_EQ(decode(b, r, 0), std::make_pair(4, r)) << r;
    EXPECT_EQ(b.episode[r], 4u);
    EXPECT_EQ(b.start[r], r);
    EXPECT_EQ(b.subset[r], 1);
  }
  Batch again;
  ASSERT_TRUE(s->episode_windows(1, 4, &again).ok());
  EXPECT_EQ(again.img, b.img) << "the views are chosen by a hash, not at random";
  EXPECT_EQ(s->episode_windows(1, 6, &b).code(), StatusCode::kNotFound);
  EXPECT_EQ(s->episode_windows(2, 0, &b).code(), StatusCode::kInvalidArgument);
}

TEST_F(DataTest, SplitIsStableDisjointAndAboutTheFraction) {
  const std::string small = dir_.path() + "/small", grown = dir_.path() + "/grown";
  ASSERT_TRUE(write_set(small, {{.name = "alpha", .episodes = 200}}).ok());
  ASSERT_TRUE(write_set(grown, {{.name = "alpha", .episodes = 260}}).ok());
  auto val_ids = [](const std::vector<Batch>& v) {
    std::set<int> ids;
    for (const auto& b : v)
      for (int r = 0; r < b.B; ++r) ids.insert(decode(b, r, 0).first);
    return ids;
  };
  WindowOptions o = options();
  o.shards = {small};
  auto s = open_ok(o);
  ASSERT_TRUE(s);
  const SubsetStats& st = s->subsets().at(0);
  EXPECT_EQ(st.train_episodes + st.val_episodes, 200u);
  EXPECT_GT(st.val_episodes, 25u);
  EXPECT_LT(st.val_episodes, 55u);
  // max_windows above the validation steps: one window per validation step.
  auto v = s->validation(32, 100000);
  ASSERT_TRUE(v.ok()) << v.status().to_string();
  std::set<int> val = val_ids(*v);
  EXPECT_EQ(val.size(), st.val_episodes);
  int windows = 0;
  for (const auto& b : *v) {
    EXPECT_LE(b.B, 32);
    windows += b.B;
  }
  EXPECT_EQ(uint64_t(windows), st.val_steps);
  // The public split rule is the sampler's (rold diagnose holds out the same episodes).
  std::set<uint64_t> val_k;
  for (const auto& b : *v)
    for (int r = 0; r < b.B; ++r) val_k.insert(b.episode[r]);
  for (uint64_t k = 0; k < 200; ++k) EXPECT_EQ(is_validation_episode("alpha", k, 0.2), val_k.count(k) == 1) << k;
  // Train windows never come from validation episodes.
  for (const auto& b : take(*s, 20, 32))
    for (int r = 0; r < b.B; ++r) EXPECT_FALSE(val.count(decode(b, r, 0).first)) << decode(b, r, 0).first;
  // The same set however far the train stream is; a bounded one is the same every call.
  auto v2 = s->validation(32, 100000);
  ASSERT_TRUE(v2.ok());
  ASSERT_EQ(v->size(), v2->size());
  for (size_t i = 0; i < v->size(); ++i) EXPECT_TRUE(same((*v)[i], (*v2)[i]));
  auto few = s->validation(8, 20), few2 = s->validation(8, 20);
  ASSERT_TRUE(few.ok() && few2.ok());
  ASSERT_EQ(few->size(), 3u);
  EXPECT_EQ(few->back().B, 4);
  for (size_t i = 0; i < few->size(); ++i) EXPECT_TRUE(same((*few)[i], (*few2)[i]));
  EXPECT_GT(val_ids(*few).size(), 10u);  // spread over the episodes
  // Appending episodes keeps the split of the old ones.
  o.shards = {grown};
  auto g = open_ok(o);
  ASSERT_TRUE(g);
  auto gv = g->validation(32, 100000);
  ASSERT_TRUE(gv.ok());
  std::set<int> old_part;
  for (int id : val_ids(*gv))
    if (id < 200) old_part.insert(id);
  EXPECT_EQ(old_part, val);
  // No validation episodes: an empty set, not an error.
  o.val_fraction = 0;
  auto none = open_ok(o);
  ASSERT_TRUE(none);
  auto nv = none->validation(8, 100);
  ASSERT_TRUE(nv.ok());
  EXPECT_TRUE(nv->empty());
}

TEST_F(DataTest, SubsetFrequenciesFollowTheWeights) {
  ASSERT_TRUE(write_set(dir_.path(), {{.name = "a", .episodes = 60, .min_steps = 10, .max_steps = 10},
                                      {.name = "b", .episodes = 20, .min_steps = 10, .max_steps = 10}})
                  .ok());
  auto share_of_b = [](WindowSampler& s) {
    Batch b;
    EXPECT_TRUE(s.next(4000, &b).ok());
    int nb = 0;
    for (int x : b.subset) nb += x == 1;
    return nb / 4000.0;
  };
  WindowOptions o = options();
  o.val_fraction = 0;
  o.block_episodes = 32;
  o.windows_per_episode = 1;
  auto by_size = open_ok(o);
  ASSERT_TRUE(by_size);
  EXPECT_EQ(by_size->subsets()[1].name, "b");
  EXPECT_DOUBLE_EQ(by_size->subsets()[1].weight, 0.25);
  EXPECT_NEAR(share_of_b(*by_size), 0.25, 0.03);
  o.weights = {{"a", 1.0}, {"b", 3.0}};
  auto configured = open_ok(o);
  ASSERT_TRUE(configured);
  EXPECT_DOUBLE_EQ(configured->subsets()[1].weight, 0.75);
  EXPECT_NEAR(share_of_b(*configured), 0.75, 0.03);
  o.weights = {{"b", 1.0}};  // others 0
  auto only_b = open_ok(o);
  ASSERT_TRUE(only_b);
  EXPECT_EQ(share_of_b(*only_b), 1.0);
  o.weights = {{"a", 1.0}, {"zzz", 1.0}};
  auto bad = WindowSampler::open(o);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kNotFound);
  EXPECT_NE(bad.status().message().find("'zzz'"), std::string::npos) << bad.status().to_string();
}

TEST_F(DataTest, ExcludedSubsetIsSkippedAndDescribed) {
  ASSERT_TRUE(write_set(dir_.path(), {{.name = "arm"}, {.name = "nav", .norm = "", .excluded = true}}).ok());
  auto s = open_ok(options());
  ASSERT_TRUE(s);
  ASSERT_EQ(s->subsets().size(), 1u);
  EXPECT_EQ(s->subsets()[0].name, "arm");
  Batch b;
  ASSERT_TRUE(s->next(200, &b).ok());
  for (int x : b.subset) EXPECT_EQ(x, 0);
  nlohmann::json d = s->describe();
  ASSERT_EQ(d["skipped"].size(), 1u);
  EXPECT_EQ(d["skipped"][0]["name"], "nav");
  EXPECT_NE(d["skipped"][0]["reason"].get<std::string>().find("mobile base"), std::string::npos) << d.dump();
  EXPECT_EQ(d["subsets"][0]["name"], "arm");
  EXPECT_EQ(d["subsets"][0]["train_episodes"].get<uint64_t>() + d["subsets"][0]["val_episodes"].get<uint64_t>(),
            20u);
  EXPECT_EQ(d["horizon"], 4);
  EXPECT_EQ(d["feature_dim"], 4);
  // Naming the excluded subset with a weight is an error, not a silent zero.
  WindowOptions o = options();
  o.weights = {{"arm", 1.0}, {"nav", 1.0}};
  auto bad = WindowSampler::open(o);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("'nav'"), std::string::npos);
}

TEST_F(DataTest, PretrainNormalizationIsApplied) {
  ASSERT_TRUE(write_set(dir_.path(), {{.name = "p", .episodes = 80, .norm = "pretrain"}}).ok());
  auto s = open_ok(options());
  ASSERT_TRUE(s);
  Batch b;
  ASSERT_TRUE(s->next(256, &b).ok());
  bool clipped = false, inside = false;
  for (int r = 0; r < b.B; ++r)
    for (int j = 0; j < b.h; ++j)
      for (int d = 0; d < 7; ++d) {
        const size_t i = (size_t(r) * b.h + j) * 7 + d;
        EXPECT_GE(b.actions[i], -1.f);
        EXPECT_LE(b.actions[i], 1.f);
        if (d >= 5) {  // absent in the normalization: 0 and masked
          EXPECT_EQ(b.actions[i], 0.f);
          EXPECT_EQ(b.mask[i], 0.f);
        }
        if (d == 0) {
          clipped |= b.actions[i] == 1.f;  // ids >= 50 are above high = 50000
          inside |= b.actions[i] < 0.99f;
        }
      }
  EXPECT_TRUE(clipped);
  EXPECT_TRUE(inside);
}

// Several roots: the subsets of both, read from their own sets, are the stream of one set
// that holds them all (the same episodes: the same windows, batch for batch, in training,
// validation and describe()); a subset in two roots is refused naming both.
TEST_F(DataTest, SeveralRootsAreSampledAsOneSet) {
  ScratchDir d;
  const std::vector<SubsetSpec> a = {{.name = "alpha", .episodes = 12}, {.name = "gamma", .episodes = 6}};
  const std::vector<SubsetSpec> b = {{.name = "beta", .episodes = 9, .norm = "pretrain"}};
  ASSERT_TRUE(write_set(d.path() + "/a", a).ok());
  ASSERT_TRUE(write_set(d.path() + "/b", b).ok());
  ASSERT_TRUE(write_set(d.path() + "/ab", {a[0], a[1], b[0]}).ok());
  WindowOptions two = options(), one = options();
  two.shards = {d.path() + "/a", d.path() + "/b"};
  one.shards = {d.path() + "/ab"};
  auto s2 = open_ok(two), s1 = open_ok(one);
  ASSERT_TRUE(s1 && s2);
  ASSERT_EQ(s2->subsets().size(), 3u);
  EXPECT_EQ(s2->subsets()[1].name, "beta");
  std::set<int> seen;
  const auto x = take(*s2, 12, 16), y = take(*s1, 12, 16);
  for (size_t i = 0; i < x.size(); ++i) {
    EXPECT_TRUE(same(x[i], y[i])) << "batch " << i;
    seen.insert(x[i].subset.begin(), x[i].subset.end());
  }
  EXPECT_EQ(seen, (std::set<int>{0, 1, 2}));  // windows of both roots
  // beta's pretrain normalization came with it from b: its dims 5 and 6 are masked.
  for (const Batch& bt : x)
    for (int r = 0; r < bt.B; ++r)
      if (bt.subset[r] == 1) {
        EXPECT_EQ(bt.mask[(size_t(r) * bt.h) * 7 + 5], 0.f);
      }
  auto v2 = s2->validation(8, 40), v1 = s1->validation(8, 40);
  ASSERT_TRUE(v1.ok() && v2.ok());
  ASSERT_EQ(v2->size(), v1->size());
  for (size_t i = 0; i < v1->size(); ++i) EXPECT_TRUE(same((*v2)[i], (*v1)[i]));
  const nlohmann::json desc = s2->describe();
  EXPECT_EQ(desc["shards"], nlohmann::json::array({d.path() + "/a", d.path() + "/b"}));
  EXPECT_EQ(s1->describe()["shards"], d.path() + "/ab");  // one root: its path, as before
  nlohmann::json rest2 = desc, rest1 = s1->describe();
  rest2.erase("shards");
  rest1.erase("shards");
  EXPECT_EQ(rest2, rest1);

  // The same subset in two roots.
  ASSERT_TRUE(write_set(d.path() + "/c", {{.name = "beta", .episodes = 3}}).ok());
  WindowOptions clash = options();
  clash.shards = {d.path() + "/a", d.path() + "/b", d.path() + "/c"};
  auto bad = WindowSampler::open(clash);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().message(), "subset 'beta' is in two shard sets, " + d.path() + "/b and " + d.path() +
                                        "/c: merge them into one with rold merge, or give one of them");
  EXPECT_EQ(bad.status().key(), "data.shards");
  clash.shards = {};
  EXPECT_EQ(WindowSampler::open(clash).status().code(), StatusCode::kInvalidArgument);
}

TEST_F(DataTest, BadInputsNameTheSubset) {
  {
    ScratchDir d;
    ASSERT_TRUE(write_set(d.path() + "/n", {{.name = "good"}, {.name = "raw", .norm = ""}}).ok());
    WindowOptions o = options();
    o.shards = {d.path() + "/n"};
    auto s = WindowSampler::open(o);
    ASSERT_FALSE(s.ok());
    EXPECT_EQ(s.status().code(), StatusCode::kDataError);
    EXPECT_NE(s.status().message().find("'raw'"), std::string::npos) << s.status().to_string();
    EXPECT_NE(s.status().to_string().find("normalization"), std::string::npos);
    o.subsets = {"good"};  // selecting around it works
    EXPECT_TRUE(WindowSampler::open(o).ok());
    o.subsets = {"nope"};
    EXPECT_EQ(WindowSampler::open(o).status().code(), StatusCode::kNotFound);
  }
  {
    ScratchDir d;
    ASSERT_TRUE(write_set(d.path() + "/f", {{.name = "four"}, {.name = "six", .F = 6}}).ok());
    WindowOptions o = options();
    o.shards = {d.path() + "/f"};
    auto s = WindowSampler::open(o);
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.status().message().find("'six'"), std::string::npos) << s.status().to_string();
    EXPECT_NE(s.status().message().find("feature dimension 6"), std::string::npos) << s.status().to_string();
  }
  {
    ScratchDir d;
    ASSERT_TRUE(write_set(d.path() + "/e", {{.name = "e2"}, {.name = "e0", .E = 0}, {.name = "e5", .E = 5}}).ok());
    WindowOptions o = options();
    o.shards = {d.path() + "/e"};
    auto s = WindowSampler::open(o);
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.status().message().find("'e5'"), std::string::npos) << s.status().to_string();
    o.subsets = {"e0", "e2"};  // E = 0 next to E = 2 is fine: zeros
    auto ok = open_ok(o);
    ASSERT_TRUE(ok);
    Batch b;
    ASSERT_TRUE(ok->next(64, &b).ok());
    for (int r = 0; r < b.B; ++r)
      if (ok->subsets()[b.subset[r]].name == "e0") {
        EXPECT_EQ(b.lang[size_t(r) * 2], 0.f);
      }
  }
  {
    ScratchDir d;
    ASSERT_TRUE(write_set(d.path() + "/s", {{.name = "with"}, {.name = "without", .S = 0}}).ok());
    WindowOptions o = options();
    o.shards = {d.path() + "/s"};
    EXPECT_TRUE(WindowSampler::open(o).ok());
    o.use_state = true;
    auto s = WindowSampler::open(o);
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.status().message().find("'without'"), std::string::npos) << s.status().to_string();
  }
}

TEST_F(DataTest, StreamsAManyEpisodeSetWithSmallBlocks) {
  ASSERT_TRUE(write_set(dir_.path(), {{.name = "many", .episodes = 600, .min_steps = 2, .max_steps = 6}},
                        64 << 10)
                  .ok());
  WindowOptions o = options();
  o.block_episodes = 2;
  o.windows_per_episode = 2;
  auto s = open_ok(o);
  ASSERT_TRUE(s);
  std::set<int> ids;
  for (const auto& b : take(*s, 100, 16))
    for (int r = 0; r < b.B; ++r) ids.insert(decode(b, r, 0).first % 1000);
  EXPECT_GT(ids.size(), 300u);  // 800 episode draws over ~480 train episodes
  EXPECT_EQ(s->position().block, 400u);
}

TEST_F(DataTest, ReadErrorsSurfaceFromNextWithTheFile) {
  ASSERT_TRUE(write_set(dir_.path(), {{.name = "c", .episodes = 10}}, 1 << 20).ok());
  WindowOptions o = options();
  o.val_fraction = 0;  // every episode, the damaged one too, is sampled
  auto s = open_ok(o);
  ASSERT_TRUE(s);
  Batch b;
  ASSERT_TRUE(s->next(1, &b).ok());
  const SamplerPosition before = s->position();
  // Damage the middle of the shard file after the sampler opened it.
  const std::string file = dir_.path() + "/c/shard-00000.tfrecord";
  {
    std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(0, std::ios::end);
    const auto size = static_cast<std::streamoff>(f.tellg());
    f.seekp(size / 2);
    f.put('\x5a');
  }
  ASSERT_TRUE(s->seek({5, 0}).ok());  // later blocks read again
  Status st;
  for (int i = 0; i < 20 && st.ok(); ++i) st = s->next(16, &b);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.code(), StatusCode::kDataLoss) << st.to_string();
  EXPECT_NE(st.to_string().find("shard-00000.tfrecord"), std::string::npos) << st.to_string();
  EXPECT_TRUE(st.offset().has_value());
  EXPECT_NE(s->position().block, before.block);  // it moved before the damaged block ...
  const SamplerPosition at = s->position();
  EXPECT_FALSE(s->next(16, &b).ok());            // ... and stays at it: the error repeats
  EXPECT_EQ(s->position().block, at.block);
  EXPECT_EQ(s->position().offset, at.offset);
}

}  // namespace
}  // namespace rold::trainer
