// Closed-loop evaluation (tools/eval): the inputs built from Env observations equal what
// ingest stored for the same frames (replayed from the demo's seed and actions, bit for
// bit), a random model runs end to end deterministically, the expert through the same loop
// succeeds, and inputs that do not fit are errors naming what is wrong.
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>

#include <gtest/gtest.h>

#include "rold/eval/eval.h"
#include "rold/ingest/pipeline.h"
#include "rold/trainer/encoder_train.h"
#include "rold/shards/episode.h"
#include "rold/shards/reader.h"
#include "rold/sim/robomimic.h"
#include "rold/trainer/checkpoint.h"
#include "tools/tools_testing.h"
#include "trainer/model_testing.h"

namespace rold::eval {
namespace {

namespace fs = std::filesystem;

constexpr uint64_t kDemoSeed = 5;

using testing::tmp_root;

// lift/{ph,mh} with 2 demos each, ingested (robomimic_lift_ph and, with the cube's pose in
// the state, robomimic_lift_ph_object). Every test of this
// binary is its own process (gtest_discover_tests), so the fixture is built once per test
// binary build and shared: made under a private name, then renamed into place.
const std::string& fixture() {
  static const std::string dir = [] {
    std::error_code ec;
    const auto stamp = fs::last_write_time("/proc/self/exe", ec).time_since_epoch().count();
    const std::string final_dir =
        tmp_root() + "/rold_eval_fixture_" + std::to_string(::getuid()) + "_" + std::to_string(stamp);
    if (fs::exists(final_dir + "/shards/manifest.json")) return final_dir;
    const std::string work = final_dir + ".tmp" + std::to_string(::getpid());
    fs::remove_all(work);
    sim::DownstreamOptions d;
    d.output = work + "/hdf5";
    d.tasks = {"lift"};
    d.demos = 2;
    d.seed = kDemoSeed;
    auto w = sim::write_downstream(d);
    if (!w.ok()) ADD_FAILURE() << w.status().to_string();
    ingest::IngestOptions io;
    io.registry = std::string(std::getenv("ROLD_SOURCE_DIR") ? std::getenv("ROLD_SOURCE_DIR") : ROLD_TEST_SOURCE_DIR) +
                  "/configs/robomimic.yaml";
    io.input = work + "/hdf5";
    io.output = work + "/shards";
    io.subsets = {"robomimic_lift_ph", "robomimic_lift_ph_object"};
    io.workers = 1;
    auto r = ingest::run_ingest(io);
    if (!r.ok()) ADD_FAILURE() << r.status().to_string();
    fs::rename(work, final_dir, ec);
    if (ec) fs::remove_all(work);  // another test process was first
    // Fixtures of earlier builds of this binary are stale.
    const std::string prefix = "rold_eval_fixture_" + std::to_string(::getuid()) + "_";
    for (const auto& de : fs::directory_iterator(tmp_root(), ec)) {
      const std::string n = de.path().filename().string();
      if (n.rfind(prefix, 0) == 0 && n.find(".tmp") == std::string::npos && de.path() != fs::path(final_dir))
        fs::remove_all(de.path(), ec);
    }
    return final_dir;
  }();
  return dir;
}

std::string shards_dir() {
  return fixture() + "/shards";
}

std::string tmp_file(const std::string& name) {
  return tmp_root() + "/rold_eval_test_" + std::to_string(::getpid()) + "_" + name;
}

// A randomly initialised tiny policy fitting the fixture's inputs (S = 9 unless told).
std::string save_random_model(trainer::ModelKind kind, int S) {
  const trainer::ModelConfig c = trainer::testing_support::one_layer_config(
      kind, {.d = 32, .heads = 2, .dz = 8, .h = 8, .F = 512, .T = 768, .S = S});
  auto m = trainer::Model<float>::create(c, 7);
  EXPECT_TRUE(m.ok()) << m.status().to_string();
  const std::string path =
      tmp_file(trainer::model_kind_name(kind) + std::string("_S") + std::to_string(S) + ".safetensors");
  Status st = trainer::save_model(path, **m);
  EXPECT_TRUE(st.ok()) << st.to_string();
  return path;
}

// Replays stored demo k in an Env built by the eval path and checks every step's eval
// inputs against what ingest stored: features bit-identical (float16), state exact.
void check_replay(const std::string& view, const std::string& root = shards_dir(), int F = 512) {
  auto b = InputBuilder::open(root, "lift_ph", view);
  ASSERT_TRUE(b.ok()) << b.status().to_string();
  InputBuilder& in = **b;
  EXPECT_EQ(in.spec().subset, "robomimic_lift_ph");
  EXPECT_EQ(in.spec().view_names(), view == "all" ? "agentview+eye_in_hand" : view);
  const size_t V = in.spec().views.size();
  EXPECT_EQ(in.spec().feature_dim, F);
  EXPECT_EQ(in.spec().state_dim, 9);
  EXPECT_EQ(in.spec().lang_dim, 768);
  EXPECT_EQ(in.spec().instruction, "lift the cube");
  auto set = shards::ShardSet::open(root);
  ASSERT_TRUE(set.ok());
  shards::Episode e;
  ASSERT_TRUE((*set)->read_episode("robomimic_lift_ph", 0, &e).ok());
  std::vector<const shards::EpisodeView*> views;  // the stored views in the spec's order
  for (const auto& vi : in.spec().views)
    for (const auto& v : e.views)
      if (v.name == vi.name) views.push_back(&v);
  ASSERT_EQ(views.size(), V);
  const shards::EpisodeView* stored = views[0];
  ASSERT_EQ(stored->feature_dim, F);

  auto cfg = in.env_config("lift");
  ASSERT_TRUE(cfg.ok());
  ASSERT_EQ(cfg->cameras.size(), V);
  auto env = sim::Env::create(*cfg);
  ASSERT_TRUE(env.ok());
  // demo_0 is the first successful attempt of "lift/ph": find its seed by the first state.
  sim::Observation obs;
  std::vector<float> state(9), feature(size_t(F) * V), lang(768);
  bool found = false;
  for (uint64_t attempt = 0; attempt < 8 && !found; ++attempt) {
    auto o = (*env)->reset(sim::derive_seed(kDemoSeed, "lift/ph", attempt));
    ASSERT_TRUE(o.ok());
    obs = std::move(o).value();
    ASSERT_TRUE(in.state(obs, state.data()).ok());
    found = std::equal(state.begin(), state.end(), e.state.begin());
  }
  ASSERT_TRUE(found) << "no attempt seed reproduces demo_0's first state";
  ASSERT_TRUE(in.language((*env)->instruction(), lang.data()).ok());
  for (int i = 0; i < 768; ++i) ASSERT_EQ(lang[i], e.language_embedding[i]) << i;

  ASSERT_GT(e.num_steps, 10);
  // The check sees row and channel order: a flipped or RGB<->BGR-swapped frame differs.
  {
    auto differs = [&](const sim::Image& im) {
      EXPECT_TRUE(in.image_feature(im, feature.data()).ok());
      int n = 0;
      for (int i = 0; i < F; ++i) n += shards::float_to_half(feature[i]) != stored->feature[i];
      return n > 0;
    };
    sim::Image flipped = obs.images[0], swapped = obs.images[0];
    const int W = flipped.width, H = flipped.height;
    for (int y = 0; y < H; ++y)
      std::copy_n(obs.images[0].rgb.begin() + (H - 1 - y) * W * 3, W * 3, flipped.rgb.begin() + y * W * 3);
    for (size_t p = 0; p + 2 < swapped.rgb.size(); p += 3) std::swap(swapped.rgb[p], swapped.rgb[p + 2]);
    EXPECT_TRUE(differs(flipped));
    EXPECT_TRUE(differs(swapped));
  }
  int feature_mismatches = 0, state_mismatches = 0;
  for (int64_t t = 0; t < e.num_steps; ++t) {
    ASSERT_EQ(obs.images.size(), V);
    ASSERT_TRUE(in.image_features(obs.images, feature.data()).ok());
    ASSERT_TRUE(in.state(obs, state.data()).ok());
    for (size_t v = 0; v < V; ++v)
      for (int i = 0; i < F; ++i)
        feature_mismatches += shards::float_to_half(feature[v * F + i]) != views[v]->feature[t * F + i];
    for (int i = 0; i < 9; ++i) state_mismatches += state[i] != e.state[t * 9 + i];
    auto next = (*env)->step(std::span<const float>(e.action.data() + t * 7, 7));
    ASSERT_TRUE(next.ok());
    obs = std::move(next).value();
  }
  EXPECT_EQ(feature_mismatches, 0) << "over " << e.num_steps << " steps";
  EXPECT_EQ(state_mismatches, 0);
  EXPECT_TRUE((*env)->success());  // the replayed demo succeeds again: the replay is faithful
}

TEST(Eval, AgentviewFeatureAndStateEqualWhatIngestStored) {
  check_replay("agentview");
}
// A policy fine-tuned with data.all_views reads both cameras, in the sampler's order.
TEST(Eval, AllViewsFeaturesEqualWhatIngestStored) {
  check_replay("all");
}
TEST(Eval, EyeInHandFeatureEqualsWhatIngestStored) {
  check_replay("eye_in_hand");
}

// The same replay through a trained encoder (image_encoder: trained:PATH): a few steps of
// `rold encoder train` on the fixture's own JPEGs, the demos ingested again with it; eval's
// InputBuilder rebuilds the encoder from the recorded name (path and checksum) and gives
// the stored features bit for bit. A changed encoder file is then refused.
TEST(Eval, TrainedEncoderFeatureEqualsWhatIngestStored) {
  const std::string dir = tmp_file("trained");
  fs::remove_all(dir);
  trainer::EncoderTrainOptions t;
  t.shards = shards_dir();
  t.subsets = {"robomimic_lift_ph"};
  t.output = dir + "/enc.safetensors";
  t.steps = 3;
  t.batch = 6;
  auto tr = trainer::train_image_encoder(t);
  ASSERT_TRUE(tr.ok()) << tr.status().to_string();
  ASSERT_TRUE(tr->finished);
  ingest::IngestOptions io;
  io.registry = std::string(std::getenv("ROLD_SOURCE_DIR") ? std::getenv("ROLD_SOURCE_DIR") : ROLD_TEST_SOURCE_DIR) +
                "/configs/robomimic.yaml";
  io.input = fixture() + "/hdf5";
  io.output = dir + "/shards";
  io.subsets = {"robomimic_lift_ph"};
  io.workers = 1;
  io.image_encoder = "trained:" + t.output;
  auto r = ingest::run_ingest(io);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  check_replay("agentview", dir + "/shards", 288);
  // Another encoder at the same path: eval refuses to feed the policy its features.
  t.seed = 2;
  t.output = dir + "/other.safetensors";
  ASSERT_TRUE(trainer::train_image_encoder(t).ok());
  fs::rename(dir + "/other.safetensors", dir + "/enc.safetensors");
  auto b = InputBuilder::open(dir + "/shards", "lift_ph", "agentview");
  ASSERT_FALSE(b.ok());
  EXPECT_NE(b.status().to_string().find("enc.safetensors"), std::string::npos) << b.status().to_string();
  EXPECT_NE(b.status().to_string().find("CRC-32C"), std::string::npos) << b.status().to_string();
  // ... and the ingest does not resume (or re-finish) that output with other weights.
  auto again = ingest::run_ingest(io);
  ASSERT_FALSE(again.ok());
  EXPECT_NE(again.status().to_string().find("different shard set or ingest"), std::string::npos)
      << again.status().to_string();
  fs::remove_all(dir);
}

TEST(Eval, CanonicalViewIsTheDefault) {
  auto b = InputBuilder::open(shards_dir(), "robomimic_lift_ph", "");
  ASSERT_TRUE(b.ok()) << b.status().to_string();
  EXPECT_EQ((*b)->spec().view_names(), "agentview");
  EXPECT_EQ((*b)->spec().views.at(0).camera, sim::CameraMount::kFront);
  EXPECT_EQ((*b)->spec().image_encoder, "builtin:1380928580");
  EXPECT_EQ((*b)->spec().text_encoder, "hashed:768");
}

// The obs-agnostic ATA ablation's LPG still reads the observation: fine-tuned on both
// cameras it is fed both (it once got one view's buffer and read past it), and a policy
// with more image tokens than the subset has views is refused.
TEST(Eval, ObsAgnosticLpgIsFedEveryView) {
  trainer::ModelConfig c = trainer::testing_support::one_layer_config(
      trainer::ModelKind::kLpg, {.d = 32, .heads = 2, .dz = 8, .h = 8, .F = 512, .T = 768, .S = 9});
  c.obs_agnostic = true;
  ASSERT_TRUE(c.reads_observation());
  c.n_img = 2;
  auto m = trainer::Model<float>::create(c, 7);
  ASSERT_TRUE(m.ok()) << m.status().to_string();
  EvalOptions o;
  o.checkpoint = tmp_file("lpg_obs_agnostic_2views.safetensors");
  ASSERT_TRUE(trainer::save_model(o.checkpoint, **m).ok());
  o.shards = shards_dir();
  o.subset = "lift_ph";
  o.task = "lift";
  o.episodes = 1;
  o.max_steps = 16;
  o.sample.steps = 4;
  auto r = evaluate_policy(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ(r->view, "agentview+eye_in_hand");
  c.n_img = 3;
  auto m3 = trainer::Model<float>::create(c, 7);
  ASSERT_TRUE(m3.ok());
  ASSERT_TRUE(trainer::save_model(o.checkpoint, **m3).ok());
  auto bad = evaluate_policy(o);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("n_img = 3, evaluation feeds 2 image feature(s) (agentview+eye_in_hand)"),
            std::string::npos)
      << bad.status().to_string();
  std::filesystem::remove(o.checkpoint);
}

TEST(Eval, RandomModelRunsEndToEndAndIsDeterministic) {
  EvalOptions o;
  o.checkpoint = save_random_model(trainer::ModelKind::kLpg, 9);
  o.shards = shards_dir();
  o.subset = "lift_ph";
  o.task = "lift";
  o.episodes = 2;
  o.seed = 1000;
  o.execute_steps = 8;
  o.max_steps = 0;  // the task's own limit
  o.sample.steps = 10;
  auto a = evaluate_policy(o);
  ASSERT_TRUE(a.ok()) << a.status().to_string();
  ASSERT_EQ(a->episodes, 2);
  ASSERT_EQ(a->per_episode.size(), 2u);
  int successes = 0;
  long predictions = 0;
  double steps = 0;
  for (size_t i = 0; i < a->per_episode.size(); ++i) {
    const auto& ep = a->per_episode[i];
    EXPECT_EQ(ep.seed, 1000 + i);
    EXPECT_GT(ep.steps, 0);
    EXPECT_LE(ep.steps, 100);  // lift: 10 s at 10 Hz
    EXPECT_GE(ep.predictions, (ep.steps + 7) / 8);
    EXPECT_LE(ep.predictions, ep.steps);
    successes += ep.success;
    predictions += ep.predictions;
    steps += ep.steps;
  }
  EXPECT_EQ(a->successes, successes);
  EXPECT_EQ(a->predictions, predictions);
  EXPECT_DOUBLE_EQ(a->mean_steps, steps / 2);
  EXPECT_DOUBLE_EQ(a->success_rate, successes / 2.0);
  EXPECT_GT(a->ms_per_prediction, 0);
  o.workers = 2;  // the episodes on two threads: the same outcomes
  auto b = evaluate_policy(o);
  ASSERT_TRUE(b.ok()) << b.status().to_string();
  auto strip = [](nlohmann::json j) {
    j.erase("ms_per_prediction");
    j.erase("seconds");
    return j;
  };
  EXPECT_EQ(strip(a->to_json()), strip(b->to_json()));
  o.workers = 1;
  // --zero-latent: the LPG left out, its ATA decodes z = 0; the result says so
  o.sample.zero_latent = true;
  auto z = evaluate_policy(o);
  ASSERT_TRUE(z.ok()) << z.status().to_string();
  EXPECT_EQ(z->sampler, "none: z = 0 decoded");
  EXPECT_EQ(z->episodes, 2);
  EXPECT_EQ(a->sampler, "ddim-10");
  // A model trained without the state (S = 0) is fine: the state is not fed.
  fs::remove(o.checkpoint);
  o.checkpoint = save_random_model(trainer::ModelKind::kDp, 0);
  o.episodes = 1;
  auto no_latent = evaluate_policy(o);  // still zero_latent: DP has no latent to set
  ASSERT_FALSE(no_latent.ok());
  EXPECT_EQ(no_latent.status().message(), "zero_latent: a dp policy does not sample a latent (lpg policies do)");
  o.sample.zero_latent = false;
  auto c = evaluate_policy(o);
  EXPECT_TRUE(c.ok()) << c.status().to_string();
  fs::remove(o.checkpoint);
  // The LISA-like baseline: the predicted code's row decoded, chunks executed as they come.
  o.checkpoint = save_random_model(trainer::ModelKind::kLisa, 9);
  auto d = evaluate_policy(o);
  ASSERT_TRUE(d.ok()) << d.status().to_string();
  EXPECT_EQ(d->model_kind, "lisa");
  EXPECT_FALSE(d->temporal_ensemble);
  EXPECT_EQ(d->sampler, "");  // not a diffusion policy
  fs::remove(o.checkpoint);
}

TEST(Eval, ThePapersProtocolIsTheDefault) {
  const EvalOptions d;
  EXPECT_EQ(d.episodes, 50);
  EXPECT_EQ(d.max_steps, 400);
  EXPECT_FALSE(d.allow_privileged_state);
  // The step limit is the Env's, whatever the task's own time limit.
  EvalOptions o;
  o.checkpoint = save_random_model(trainer::ModelKind::kDp, 9);
  o.shards = shards_dir();
  o.subset = "lift_ph";
  o.task = "lift";
  o.episodes = 2;
  o.max_steps = 130;  // above lift's 100
  o.sample.steps = 5;
  auto r = evaluate_policy(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ(r->max_steps, 130);
  for (const auto& ep : r->per_episode) EXPECT_TRUE(ep.success || ep.steps == 130) << ep.steps;
  const auto j = r->to_json();
  EXPECT_EQ(j["protocol"], "paper");
  EXPECT_EQ(j["model_kind"], "dp");
  EXPECT_EQ(j["sampler"], "ddim-5");
  EXPECT_TRUE(j["privileged_state"].empty());
  // Clipping the predicted x0 (diffusers' default) is an option, recorded with the result.
  o.episodes = 1;
  o.sample.clip.clip_sample = true;
  o.sample.clip.clip_range = 1.0;
  auto c = evaluate_policy(o);
  ASSERT_TRUE(c.ok()) << c.status().to_string();
  EXPECT_EQ(c->sampler, "ddim-5 clip 1");
  fs::remove(o.checkpoint);
}

TEST(Eval, APolicyThatReadsTheObjectPoseIsRefusedUnlessAllowed) {
  auto b = InputBuilder::open(shards_dir(), "lift_ph_object", "");
  ASSERT_TRUE(b.ok()) << b.status().to_string();
  EXPECT_EQ((*b)->spec().privileged_state, std::vector<std::string>{"obs/object"});
  EXPECT_GT((*b)->spec().state_dim, 9);
  auto plain = InputBuilder::open(shards_dir(), "lift_ph", "");
  ASSERT_TRUE(plain.ok());
  EXPECT_TRUE((*plain)->spec().privileged_state.empty());

  EvalOptions o;
  o.checkpoint = save_random_model(trainer::ModelKind::kLpg, (*b)->spec().state_dim);
  o.shards = shards_dir();
  o.subset = "lift_ph_object";
  o.task = "lift";
  o.episodes = 1;
  o.max_steps = 20;
  o.sample.steps = 5;
  auto r = evaluate_policy(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("includes privileged state (obs/object)"), std::string::npos)
      << r.status().message();
  o.allow_privileged_state = true;
  r = evaluate_policy(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ(r->privileged_state, std::vector<std::string>{"obs/object"});
  EXPECT_EQ(r->to_json()["protocol"], "privileged state");
  fs::remove(o.checkpoint);
  // A policy that reads no state reads no object pose either.
  o.allow_privileged_state = false;
  o.checkpoint = save_random_model(trainer::ModelKind::kLpg, 0);
  r = evaluate_policy(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_TRUE(r->privileged_state.empty());
  fs::remove(o.checkpoint);
}

TEST(Eval, TemporalEnsembleIsTheWeightedMeanOfTheCoveringChunks) {
  const int h = 4, A = 2;
  const double m = 0.5;
  TemporalEnsemble e(h, A, m);
  // chunk k, predicted at step k: value 10 k + row, dimension 1 negated.
  auto chunk = [&](int k) {
    std::vector<float> c(h * A);
    for (int r = 0; r < h; ++r) c[r * A] = float(10 * k + r), c[r * A + 1] = -float(10 * k + r);
    return c;
  };
  for (int t = 0; t < 7; ++t) {
    e.add(t, chunk(t).data());
    const auto a = e.action(t);
    double num = 0, den = 0;
    int i = 0;
    for (int k = std::max(0, t - h + 1); k <= t; ++k, ++i) {  // oldest first: i = 0
      num += std::exp(-m * i) * (10 * k + (t - k));
      den += std::exp(-m * i);
    }
    EXPECT_NEAR(a[0], num / den, 1e-4) << "step " << t;
    EXPECT_NEAR(a[1], -num / den, 1e-4) << "step " << t;
  }
  e.add(0, chunk(9).data());  // a new episode forgets the old chunks
  EXPECT_FLOAT_EQ(e.action(0)[0], 90.f);
}

TEST(Eval, ActIsEnsembledAtEveryStep) {
  EvalOptions o;
  o.checkpoint = save_random_model(trainer::ModelKind::kAct, 9);
  o.shards = shards_dir();
  o.subset = "lift_ph";
  o.task = "lift";
  o.episodes = 1;
  o.max_steps = 24;
  auto r = evaluate_policy(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_TRUE(r->temporal_ensemble);
  for (const auto& ep : r->per_episode) EXPECT_EQ(ep.predictions, ep.steps);
  o.ensemble = EvalOptions::Ensemble::kOff;
  r = evaluate_policy(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_FALSE(r->temporal_ensemble);
  for (const auto& ep : r->per_episode) EXPECT_EQ(ep.predictions, (ep.steps + 7) / 8);
  fs::remove(o.checkpoint);
}

TEST(Eval, TheExpertThroughTheSameLoopSucceeds) {
  auto b = InputBuilder::open(shards_dir(), "lift_ph", "");
  ASSERT_TRUE(b.ok()) << b.status().to_string();
  EvalOptions o;
  o.task = "lift";
  o.episodes = 3;
  sim::Rng rng(3);
  int calls = 0;
  ChunkPolicy expert = [&](sim::Env& env, const trainer::Inputs<float>& in, uint64_t) -> Result<std::vector<float>> {
    ++calls;
    EXPECT_EQ(in.B, 1);
    EXPECT_NE(in.state, nullptr);
    bool finished = false;
    return env.expert_action({0.04, 0.0, 0.01}, rng, &finished);
  };
  auto r = evaluate_with(o, **b, expert);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ(r->successes, 3);
  EXPECT_EQ(r->predictions, calls);
  for (const auto& ep : r->per_episode) EXPECT_EQ(ep.predictions, ep.steps);  // chunks of one action
}

TEST(Eval, InputsThatDoNotFitAreClearErrors) {
  EvalOptions o;
  o.shards = shards_dir();
  o.subset = "lift_ph";
  o.task = "lift";
  o.episodes = 1;
  o.checkpoint = save_random_model(trainer::ModelKind::kLpg, 5);
  auto r = evaluate_policy(o);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("S = 5, the subset's state has 9 values"), std::string::npos)
      << r.status().message();

  fs::remove(o.checkpoint);
  o.checkpoint = save_random_model(trainer::ModelKind::kLpg, 9);
  const std::string good = o.checkpoint;
  o.task = "fly";
  r = evaluate_policy(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("unknown downstream task 'fly'"), std::string::npos) << r.status().message();

  o.task = "lift";
  o.subset = "lift_xx";
  r = evaluate_policy(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("subset 'lift_xx' is not in the shard set"), std::string::npos)
      << r.status().message();
  EXPECT_NE(r.status().message().find("robomimic_lift_ph"), std::string::npos) << r.status().message();

  o.subset = "lift_ph";
  o.view = "side";
  r = evaluate_policy(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(
      r.status().message().find("view 'side' is not a view of subset 'robomimic_lift_ph' (agentview, eye_in_hand)"),
      std::string::npos)
      << r.status().message();

  o.view = "";
  o.checkpoint = tmp_file("missing.safetensors");
  r = evaluate_policy(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().to_string().find("missing.safetensors"), std::string::npos) << r.status().to_string();
  fs::remove(good);
}

}  // namespace
}  // namespace rold::eval
