// Act: one action chunk from a policy checkpoint for one observation (server/PROTOCOL.md,
// "Act").
#include <random>
#include <string>
#include <vector>

#include "rold/trainer/model_kind.h"

#include "service_impl.h"

namespace rold::server {
using namespace detail;

namespace {

constexpr uint32_t kMaxActSteps = 1000;  // DDIM steps (the schedule's length)

}  // namespace

void Service::Impl::on_act(const rold_dds_ActRequest& r) {
  std::string client = str(r.client_id);
  if (bad_id(client)) return;
  auto j = std::make_shared<ActJob>();
  j->client_id = client;
  j->checkpoint_id = str(r.checkpoint_id);
  j->sampler = str(r.sampler);
  j->request_id = r.request_id;
  j->steps = r.steps;
  j->has_seed = r.has_seed;
  j->seed = r.seed;
  if (bad_id(j->checkpoint_id))
    return act_reply(client, r.request_id, rold_dds_ERR_BAD_REQUEST, "checkpoint_id must be 1..256 characters");
  j->img = vec(r.img);
  j->state = vec(r.state);
  j->lang = vec(r.lang);
  if (!submit(client, [this, j] { do_act(*j); })) {
    ++counters.busy;
    act_reply(client, r.request_id, rold_dds_ERR_BUSY, "too many requests in flight; retry later");
  }
}

void Service::Impl::do_act(ActJob& j) {
  auto reply = [&](int32_t code, const std::string& msg) { act_reply(j.client_id, j.request_id, code, msg); };
  auto meta = catalog.find(j.checkpoint_id);
  if (!meta) return reply(rold_dds_ERR_UNKNOWN_CHECKPOINT, "unknown checkpoint '" + j.checkpoint_id + "'");
  auto lm = model_for(*meta);
  if (!lm.ok()) return reply(rold_dds_ERR_IO, "cannot load model: " + lm.status().to_string());
  const trainer::ModelConfig& cfg = lm.value()->model->config();
  if (cfg.kind == trainer::ModelKind::kAta)
    return reply(rold_dds_ERR_UNIMPLEMENTED, "an 'ata' checkpoint is not a policy (act, lisa, lpg, lpg_regress or dp)");
  trainer::SampleOptions so;
  auto sampler = trainer::parse_sampler(j.sampler);
  if (!sampler.ok()) return reply(rold_dds_ERR_BAD_REQUEST, sampler.status().message());
  so.sampler = *sampler;
  const bool stepped = so.sampler == trainer::Sampler::kDdim || so.sampler == trainer::Sampler::kDpm2m;
  if (stepped && (j.steps < 1 || j.steps > kMaxActSteps))
    return reply(rold_dds_ERR_BAD_REQUEST,
                 j.sampler + " steps must be 1.." + std::to_string(kMaxActSteps) + ", got " + std::to_string(j.steps));
  so.steps = static_cast<int>(j.steps);
  so.seed = j.has_seed ? j.seed : (uint64_t(std::random_device{}()) << 32) ^ std::random_device{}();
  auto shape_err = [&](const char* name, size_t got, size_t want, const char* shape) {
    return reply(rold_dds_ERR_BAD_REQUEST, std::string(name) + " has " + std::to_string(got) + " floats, expected " +
                                               std::to_string(want) + " (" + shape + ")");
  };
  bool need_img = cfg.reads_observation() && cfg.n_img > 0;
  bool need_state = cfg.reads_observation() && cfg.S > 0;
  size_t n_img = need_img ? size_t(cfg.n_img) * cfg.F : 0, n_state = need_state ? size_t(cfg.S) : 0;
  if (j.img.size() != n_img) return shape_err("img", j.img.size(), n_img, "n_img x F");
  if (j.state.size() != n_state) return shape_err("state", j.state.size(), n_state, "S");
  if (!j.lang.empty() && j.lang.size() != size_t(cfg.T)) return shape_err("lang", j.lang.size(), cfg.T, "T");
  if (cfg.task_aware && j.lang.empty())
    return reply(rold_dds_ERR_BAD_REQUEST, "this model is task-aware: lang [T] is required");
  for (auto* v : {&j.img, &j.state, &j.lang})
    if (!all_finite(*v)) return reply(rold_dds_ERR_NOT_FINITE, "NaN or Inf in an input tensor");
  if (j.lang.empty()) j.lang.assign(cfg.T, 0.0f);  // the instruction is ignored
  trainer::Inputs<float> in;
  in.B = 1;
  in.img = need_img ? j.img.data() : nullptr;
  in.state = need_state ? j.state.data() : nullptr;
  in.lang = j.lang.data();
  std::vector<float> actions(size_t(cfg.h) * cfg.A);
  Result<trainer::SampleStats> r = trainer::SampleStats{};
  {
    std::lock_guard<std::mutex> lock(lm.value()->mu);
    LoadedModel& m = *lm.value();
    if (!m.policy) m.policy = std::make_unique<trainer::Policy>(*m.model);
    r = m.policy->predict(in, so, actions.data());
  }
  if (!r.ok()) {
    bool bad = r.status().code() == StatusCode::kInvalidArgument;
    return reply(bad ? rold_dds_ERR_BAD_REQUEST : rold_dds_ERR_INTERNAL, r.status().message());
  }
  if (!all_finite(actions)) return reply(rold_dds_ERR_INTERNAL, "the sampler produced NaN or Inf");
  act_reply(j.client_id, j.request_id, rold_dds_ERR_OK, "", static_cast<uint32_t>(cfg.h), static_cast<uint32_t>(cfg.A),
            &actions);
}

void Service::Impl::act_reply(const std::string& client, uint64_t rid, int32_t code, const std::string& msg, uint32_t h,
                              uint32_t a, std::vector<float>* actions) {
  rold_dds_ActReply r{};
  r.client_id = const_cast<char*>(client.c_str());
  r.request_id = rid;
  r.code = code;
  r.message = const_cast<char*>(msg.c_str());
  r.h = h;
  r.a = a;
  std::vector<float> empty;
  r.actions = seq_view(actions ? *actions : empty);
  if (code != rold_dds_ERR_OK) ++counters.replies_error;
  dds_write(reply_writer(w_act, &IdentityWriters::act, client), &r);
}

}  // namespace rold::server
