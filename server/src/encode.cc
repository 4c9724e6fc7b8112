// Encode: a batch of action chunks (and their observations) to the model's latents
// (server/PROTOCOL.md, "Encode").
#include <string>
#include <vector>

#include "rold/trainer/model_kind.h"

#include "service_impl.h"

namespace rold::server {
using namespace detail;

void Service::Impl::on_encode(const rold_dds_EncodeRequest& r) {
  std::string client = str(r.client_id), ckpt = str(r.checkpoint_id);
  if (bad_id(client)) return;
  if (bad_id(ckpt))
    return encode_reply(client, r.request_id, rold_dds_ERR_BAD_REQUEST, "checkpoint_id must be 1..256 characters");
  if (r.batch == 0 || r.batch > rold_dds_MAX_ENCODE_BATCH)
    return encode_reply(
        client, r.request_id, rold_dds_ERR_OVERSIZE,
        "batch must be 1.." + std::to_string(rold_dds_MAX_ENCODE_BATCH) + ", got " + std::to_string(r.batch));
  auto j = std::make_shared<EncodeJob>();
  j->client_id = client;
  j->checkpoint_id = ckpt;
  j->request_id = r.request_id;
  j->batch = r.batch;
  j->actions = vec(r.actions);
  j->mask = vec(r.mask);
  j->img = vec(r.img);
  j->state = vec(r.state);
  j->lang = vec(r.lang);
  if (!submit(client, [this, j] { do_encode(*j); })) {
    ++counters.busy;
    encode_reply(client, r.request_id, rold_dds_ERR_BUSY, "too many requests in flight; retry later");
  }
}

void Service::Impl::do_encode(EncodeJob& j) {
  auto meta = catalog.find(j.checkpoint_id);
  if (!meta)
    return encode_reply(j.client_id, j.request_id, rold_dds_ERR_UNKNOWN_CHECKPOINT,
                        "unknown checkpoint '" + j.checkpoint_id + "'");
  auto lm = model_for(*meta);
  if (!lm.ok())
    return encode_reply(j.client_id, j.request_id, rold_dds_ERR_IO, "cannot load model: " + lm.status().to_string());
  const trainer::ModelConfig& cfg = lm.value()->model->config();
  if (cfg.kind == trainer::ModelKind::kDp)
    return encode_reply(j.client_id, j.request_id, rold_dds_ERR_UNIMPLEMENTED,
                        std::string("a '") + trainer::model_kind_name(cfg.kind) + "' checkpoint has no latent encoder");
  const size_t B = j.batch;
  auto shape_err = [&](const char* name, size_t got, size_t want) {
    return std::string(name) + " has " + std::to_string(got) + " floats, expected " + std::to_string(want);
  };
  size_t n_act = B * cfg.h * cfg.A;
  if (j.actions.size() != n_act)
    return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST,
                        shape_err("actions", j.actions.size(), n_act) + " (batch x h x A)");
  if (!j.mask.empty() && j.mask.size() != n_act)
    return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST, shape_err("mask", j.mask.size(), n_act));
  bool need_img = !cfg.obs_agnostic && cfg.n_img > 0;
  bool need_state = !cfg.obs_agnostic && cfg.S > 0;
  size_t n_img = need_img ? B * cfg.n_img * cfg.F : 0, n_state = need_state ? B * cfg.S : 0;
  if (j.img.size() != n_img)
    return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST,
                        shape_err("img", j.img.size(), n_img) + " (batch x n_img x F)");
  if (j.state.size() != n_state)
    return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST,
                        shape_err("state", j.state.size(), n_state));
  if (!j.lang.empty() && j.lang.size() != B * cfg.T)
    return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST,
                        shape_err("lang", j.lang.size(), B * cfg.T));
  if (cfg.task_aware && j.lang.empty())
    return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST,
                        "this model is task-aware: lang [batch x T] is required");
  for (auto* v : {&j.actions, &j.mask, &j.img, &j.state, &j.lang})
    if (!all_finite(*v))
      return encode_reply(j.client_id, j.request_id, rold_dds_ERR_NOT_FINITE, "NaN or Inf in an input tensor");
  std::vector<float> lang_zero;
  if (j.lang.empty()) lang_zero.assign(B * cfg.T, 0.0f);  // the instruction is ignored
  trainer::Inputs<float> in;
  in.B = static_cast<int>(B);
  in.actions = j.actions.data();
  in.mask = j.mask.empty() ? nullptr : j.mask.data();
  in.img = need_img ? j.img.data() : nullptr;
  in.state = need_state ? j.state.data() : nullptr;
  in.lang = j.lang.empty() ? lang_zero.data() : j.lang.data();
  std::vector<float> mean(B * cfg.dz), logvar;
  {
    std::lock_guard<std::mutex> lock(lm.value()->mu);
    if (trainer::is_lpg(cfg.kind)) {
      lm.value()->model->lpg_encode(in, mean.data());
    } else if (cfg.kind == trainer::ModelKind::kLisa) {  // z_e before quantisation; no variance
      lm.value()->model->ata_encode(in, mean.data(), nullptr);
    } else {
      logvar.resize(B * cfg.dz);
      lm.value()->model->ata_encode(in, mean.data(), logvar.data());
    }
  }
  encode_reply(j.client_id, j.request_id, rold_dds_ERR_OK, "", static_cast<uint32_t>(B), static_cast<uint32_t>(cfg.dz),
               &mean, &logvar);
}

void Service::Impl::encode_reply(const std::string& client, uint64_t rid, int32_t code, const std::string& msg,
                                 uint32_t batch, uint32_t dz, std::vector<float>* mean, std::vector<float>* logvar) {
  rold_dds_EncodeReply r{};
  r.client_id = const_cast<char*>(client.c_str());
  r.request_id = rid;
  r.code = code;
  r.message = const_cast<char*>(msg.c_str());
  r.batch = batch;
  r.dz = dz;
  std::vector<float> empty;
  r.mean = seq_view(mean ? *mean : empty);
  r.logvar = seq_view(logvar ? *logvar : empty);
  if (code != rold_dds_ERR_OK) ++counters.replies_error;
  dds_write(reply_writer(w_encode, &IdentityWriters::encode, client), &r);
}

}  // namespace rold::server
