// One flooding process of flood_test (issue 17 item 2): writes COUNT malformed and oversized
// requests, round-robin over every request topic, as fast as the DDS writers take them, from
// many garbage client ids, then collects the replies to them. Plain DDS over the contract of
// server/PROTOCOL.md (the client library would refuse to send most of these).
//
//   flooder DOMAIN PARTITION INDEX COUNT ACT_ID ATA_ID OUT_JSON LIMIT_BYTES
//
// OUT_JSON: {"sent", "write_failed", "no_reply_expected", "over_limit", "expected", "replied",
// "ok", "codes": {"<code>": n}, "kinds": {"<kind>": [sent, replied]}, "seconds"}. A request
// whose client_id is empty or longer than 256 characters gets no reply by the protocol, nor
// does one whose sample exceeds the server's max_request_bytes (LIMIT_BYTES: DDS drops it on
// arrival); both are no_reply_expected (the latter also over_limit). Every other one should get
// exactly one error (one FetchChunk or LatentsBatch with last_in_reply / end_of_stream, one
// EncodeReply or ActReply). Every 500th request is a payload of 4 x LIMIT_BYTES (a server
// without the limit would hold it: docs/reliability.md), every 500th (shifted by 250) one
// just under LIMIT_BYTES.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/server/dds.h"

namespace {

using namespace rold::server;

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
// Payloads beyond what the server accepts: 256 Ki floats (1 MiB) in one tensor, or
// ROLD_FLOOD_HUGE_FLOATS.
size_t huge_floats() {
  const char* v = std::getenv("ROLD_FLOOD_HUGE_FLOATS");
  return v && *v ? std::strtoull(v, nullptr, 10) : size_t(1) << 18;
}

dds_sequence_float seq(std::vector<float>& v) {
  dds_sequence_float s{};
  s._maximum = s._length = static_cast<uint32_t>(v.size());
  s._buffer = v.data();
  s._release = false;
  return s;
}

// The tiny models of tests/server/server_testing.h (tiny_config): h 4, n_img 1, F 16, T 8.
struct Shapes {
  size_t h = 4, A = 0, img = 16, T = 8;
};

struct Replies {
  std::string prefix;  // every client id this process uses starts with it
  std::set<uint64_t> answered;
  std::map<int32_t, uint64_t> codes;
  uint64_t ok = 0;
  void count(const char* client, uint64_t rid, int32_t code, bool last) {
    if (!client || std::strncmp(client, prefix.c_str(), prefix.size()) != 0 || !last) return;
    if (!answered.insert(rid).second) return;
    ++codes[code];
    if (code == 0) ++ok;
  }
};

template <class T, class F>
void drain(dds_entity_t reader, F&& on) {
  void* samples[64] = {nullptr};
  dds_sample_info_t infos[64];
  for (;;) {
    dds_return_t n = dds_take(reader, samples, infos, 64, 64);
    if (n <= 0) return;
    for (dds_return_t i = 0; i < n; ++i)
      if (infos[i].valid_data) on(*static_cast<const T*>(samples[i]));
    dds_return_loan(reader, samples, n);
  }
}

int fail(const std::string& what) {
  std::fprintf(stderr, "flooder: %s\n", what.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 9) return fail("usage: flooder DOMAIN PARTITION INDEX COUNT ACT_ID ATA_ID OUT_JSON LIMIT_BYTES");
  DdsOptions dds;
  dds.domain_id = static_cast<uint32_t>(std::atoi(argv[1]));
  dds.partition = argv[2];
  const int index = std::atoi(argv[3]);
  const uint64_t count = std::strtoull(argv[4], nullptr, 10);
  const std::string act_id = argv[5], ata_id = argv[6], out_path = argv[7];
  const size_t limit_floats = std::strtoull(argv[8], nullptr, 10) / sizeof(float);
  // Nice 19: on a 2-core runner the flooders' own work (serializing megabytes of payload)
  // would otherwise take the CPU from the good client and be measured as the server's
  // slowness. The server still gets every request at its own priority.
  if (nice(19) == -1) std::perror("flooder: nice");
  Replies rep;
  rep.prefix = "flood" + std::to_string(index) + "-";

  auto participant = create_participant(dds);
  if (!participant.ok()) return fail(participant.status().to_string());
  dds_entity_t pp = participant.value();
  dds_qos_t* pq = partition_qos(dds.partition);
  dds_entity_t pub = dds_create_publisher(pp, pq, nullptr), sub = dds_create_subscriber(pp, pq, nullptr);
  dds_delete_qos(pq);
  auto writer = [&](const dds_topic_descriptor_t* d, const char* name) {
    dds_qos_t* q = request_qos();
    dds_entity_t w = dds_create_writer(pub, create_topic(pp, d, name).value(), q, nullptr);
    dds_delete_qos(q);
    return w;
  };
  auto reader = [&](const dds_topic_descriptor_t* d, const char* name) {
    dds_qos_t* q = reply_qos();
    dds_entity_t r = dds_create_reader(sub, create_topic(pp, d, name).value(), q, nullptr);
    dds_delete_qos(q);
    return r;
  };
  const dds_entity_t w_fetch = writer(&rold_dds_FetchRequest_desc, kFetchRequestTopic),
                     w_encode = writer(&rold_dds_EncodeRequest_desc, kEncodeRequestTopic),
                     w_latents = writer(&rold_dds_LatentsRequest_desc, kLatentsRequestTopic),
                     w_act = writer(&rold_dds_ActRequest_desc, kActRequestTopic);
  const dds_entity_t r_chunk = reader(&rold_dds_FetchChunk_desc, kFetchChunkTopic),
                     r_encode = reader(&rold_dds_EncodeReply_desc, kEncodeReplyTopic),
                     r_latents = reader(&rold_dds_LatentsBatch_desc, kLatentsBatchTopic),
                     r_act = reader(&rold_dds_ActReply_desc, kActReplyTopic);
  for (dds_entity_t e : {w_fetch, w_encode, w_latents, w_act, r_chunk, r_encode, r_latents, r_act})
    if (e < 0) return fail(std::string("cannot create a reader or writer: ") + dds_strretcode(e));

  // Every writer and reader matched with the server before the first request (volatile topics).
  auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  for (bool matched = false; !matched; std::this_thread::sleep_for(std::chrono::milliseconds(20))) {
    if (std::chrono::steady_clock::now() > deadline) return fail("no server matched within 20 s");
    matched = true;
    for (dds_entity_t w : {w_fetch, w_encode, w_latents, w_act}) {
      dds_publication_matched_status_t s;
      matched = matched && dds_get_publication_matched_status(w, &s) == 0 && s.current_count > 0;
    }
    for (dds_entity_t r : {r_chunk, r_encode, r_latents, r_act}) {
      dds_subscription_matched_status_t s;
      matched = matched && dds_get_subscription_matched_status(r, &s) == 0 && s.current_count > 0;
    }
  }

  auto collect = [&] {
    drain<rold_dds_FetchChunk>(
        r_chunk, [&](const auto& s) { rep.count(s.client_id, s.request_id, s.code, s.last_in_reply); });
    drain<rold_dds_EncodeReply>(r_encode, [&](const auto& s) { rep.count(s.client_id, s.request_id, s.code, true); });
    drain<rold_dds_LatentsBatch>(
        r_latents, [&](const auto& s) { rep.count(s.client_id, s.request_id, s.code, s.end_of_stream); });
    drain<rold_dds_ActReply>(r_act, [&](const auto& s) { rep.count(s.client_id, s.request_id, s.code, true); });
  };

  const Shapes act_shape{4, 0, 16, 8};
  std::vector<float> small(act_shape.img, 0.5f), short_img(act_shape.img - 1, 0.5f), nan_img(act_shape.img, 0.5f);
  nan_img[3] = kNaN;
  std::vector<float> huge(huge_floats(), 0.25f), lang(act_shape.T, 0.f), empty;
  // The sample's other fields are a few hundred bytes: under is 1 Ki floats below the limit.
  std::vector<float> over(4 * limit_floats, 0.25f), under(limit_floats - 1024, 0.25f);
  const std::string long_id(5000, 'x'), id_257(257, 'c');
  // batch 1024 (MAX_ENCODE_BATCH) with 1024 x 1 x 16 images and no actions: at the bound, wrong.
  std::vector<float> bound_img(size_t(rold_dds_MAX_ENCODE_BATCH) * act_shape.img, 0.5f);

  struct Kind {
    const char* name;
    uint64_t sent = 0, replied = 0;
  };
  std::vector<Kind> kinds = {
      {"act_unknown_checkpoint"}, {"act_img_one_short"}, {"act_img_huge"},       {"act_nan_img"},
      {"act_unknown_sampler"},    {"act_ddim_0_steps"},  {"act_of_ata"},          {"act_id_5000"},
      {"act_lang_huge"},          {"encode_batch_0"},    {"encode_batch_1025"},   {"encode_at_bound_wrong"},
      {"encode_unknown"},         {"encode_actions_huge"}, {"fetch_unknown"},     {"fetch_traversal"},
      {"fetch_0_chunks"},         {"fetch_100000_chunks"}, {"fetch_past_end"},    {"latents_no_shards"},
      {"latents_n_2M"},           {"latents_5000_episodes"}, {"client_id_empty"}, {"client_id_257"},
      {"act_img_over_limit"},     {"act_img_under_limit"},
  };
  const size_t kCycle = kinds.size() - 2;  // the last two only every 500th request
  std::map<uint64_t, size_t> kind_of;
  std::vector<uint64_t> many_episodes(5000, 1);
  uint64_t sent = 0, write_failed = 0, no_reply = 0, over_limit = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (uint64_t i = 0; i < count; ++i) {
    const size_t k = i % 500 == 499 ? kCycle : i % 500 == 249 ? kCycle + 1 : i % kCycle;
    const uint64_t rid = i + 1;
    // Garbage client ids: 61 distinct per process, with bytes outside printable ASCII.
    std::string client = rep.prefix + std::to_string(i % 61) + "\x01\x7f\xff";
    if (kinds[k].name == std::string("client_id_empty")) client.clear();
    if (kinds[k].name == std::string("client_id_257")) client = id_257;
    const bool is_over = kinds[k].name == std::string("act_img_over_limit");
    const bool replies = !client.empty() && client.size() <= 256 && !is_over;
    dds_return_t rc = 0;
    const std::string name = kinds[k].name;
    if (name.rfind("act_", 0) == 0 || name.rfind("client_id", 0) == 0) {
      rold_dds_ActRequest r{};
      std::string ckpt = name == "act_unknown_checkpoint" ? "no/such-" + std::to_string(i)
                         : name == "act_of_ata"          ? ata_id
                         : name == "act_id_5000"         ? long_id
                                                         : act_id;
      std::string sampler = name == "act_unknown_sampler" ? "euler" : "ddim";
      r.client_id = client.data();
      r.request_id = rid;
      r.checkpoint_id = ckpt.data();
      r.sampler = sampler.data();
      r.steps = name == "act_ddim_0_steps" ? 0 : 5;
      r.img = seq(name == "act_img_one_short" ? short_img
                  : name == "act_img_huge"    ? huge
                  : name == "act_nan_img"     ? nan_img
                  : is_over                   ? over
                  : name == "act_img_under_limit" ? under
                                                  : small);
      r.state = seq(empty);
      r.lang = seq(name == "act_lang_huge" ? huge : lang);
      rc = dds_write(w_act, &r);
    } else if (name.rfind("encode_", 0) == 0) {
      rold_dds_EncodeRequest r{};
      std::string ckpt = name == "encode_unknown" ? "missing" : ata_id;
      r.client_id = client.data();
      r.request_id = rid;
      r.checkpoint_id = ckpt.data();
      r.batch = name == "encode_batch_0"          ? 0
                : name == "encode_batch_1025"     ? rold_dds_MAX_ENCODE_BATCH + 1
                : name == "encode_at_bound_wrong" ? rold_dds_MAX_ENCODE_BATCH
                                                  : 2;
      r.actions = seq(name == "encode_actions_huge" ? huge : empty);
      r.mask = seq(empty);
      r.img = seq(name == "encode_at_bound_wrong" ? bound_img : small);
      r.state = seq(empty);
      r.lang = seq(empty);
      rc = dds_write(w_encode, &r);
    } else if (name.rfind("fetch_", 0) == 0) {
      rold_dds_FetchRequest r{};
      std::string ckpt = name == "fetch_unknown" ? "no/such" : ata_id;
      std::string file = name == "fetch_traversal" ? "../../etc/passwd" : "model.safetensors";
      r.client_id = client.data();
      r.request_id = rid;
      r.checkpoint_id = ckpt.data();
      r.file = file.data();
      r.first_chunk = name == "fetch_past_end" ? 1u << 30 : 0;
      r.max_chunks = name == "fetch_0_chunks" ? 0 : name == "fetch_100000_chunks" ? 100000 : 1;
      rc = dds_write(w_fetch, &r);
    } else {
      rold_dds_LatentsRequest r{};
      std::string ckpt = ata_id, shard_set = "";
      r.client_id = client.data();
      r.request_id = rid;
      r.checkpoint_id = ckpt.data();
      r.shard_set = shard_set.data();
      r.n = name == "latents_n_2M" ? 2u << 20 : name == "latents_5000_episodes" ? 0 : 16;
      if (name == "latents_5000_episodes") {
        r.episodes._maximum = r.episodes._length = static_cast<uint32_t>(many_episodes.size());
        r.episodes._buffer = many_episodes.data();
      }
      rc = dds_write(w_latents, &r);
    }
    ++kinds[k].sent;
    if (rc < 0) {
      ++write_failed;  // the writer blocked 10 s (max_blocking_time): the server did not take it
      continue;
    }
    ++sent;
    over_limit += is_over;
    if (replies)
      kind_of[rid] = k;
    else
      ++no_reply;
    if (i % 32 == 31) collect();
  }
  // The replies still coming: until every expected one arrived, or none for 5 s.
  const uint64_t expected = sent - no_reply;
  size_t seen = 0;
  auto last_new = std::chrono::steady_clock::now();
  while (rep.answered.size() < expected &&
         std::chrono::steady_clock::now() - last_new < std::chrono::seconds(5)) {
    collect();
    if (rep.answered.size() != seen) {
      seen = rep.answered.size();
      last_new = std::chrono::steady_clock::now();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  uint64_t unexpected = 0;  // replies to requests that should have none
  for (uint64_t rid : rep.answered)
    if (kind_of.count(rid))
      ++kinds[kind_of[rid]].replied;
    else
      ++unexpected;

  nlohmann::json out = {{"sent", sent},         {"write_failed", write_failed}, {"no_reply_expected", no_reply},
                        {"over_limit", over_limit},
                        {"expected", expected}, {"replied", rep.answered.size()}, {"ok", rep.ok},
                        {"unexpected_replies", unexpected},
                        {"seconds", seconds}};
  for (const auto& [code, n] : rep.codes) out["codes"][std::to_string(code)] = n;
  for (const auto& k : kinds) out["kinds"][k.name] = {k.sent, k.replied};
  std::ofstream(out_path) << out.dump(1) << "\n";
  shutdown_dds();
  return 0;
}
