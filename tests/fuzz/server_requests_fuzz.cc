// Fuzz target (the replay driver in every build; the libFuzzer binary in the whole project's
// sanitized clang build, tests/fuzz/build_server_fuzz.sh): every request type the server
// handles, on requests built from the bytes,
// without DDS transport. The handlers are Service::Impl's on_fetch, on_encode, on_latents and
// on_act (server/src/service_impl.h), called as the WaitSet thread calls them, over a catalog
// of two tiny checkpoints (an ATA, an ACT policy) written at first use; their work runs on the Impl's own pool,
// and their replies, written with dds_write on the reply writers, are captured by linking
// with -Wl,--wrap=dds_write (the writers are stand-in handles, no participant exists).
// Beyond "no crash": every reply names the request's client and id; a request with a valid
// client id gets exactly one reply (fetch: at least one chunk, the last marked; latents: a
// stream ending with end_of_stream), every error code is one of the IDL's; a fetched chunk
// carries its CRC32C; an encode or act that succeeds has finite values of the stated sizes.
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

#include "fuzz_check.h"
#include "rold/shards/crc32c.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/checkpoint_dir.h"
#include "seed_corpus.h"
#include "service_impl.h"

namespace rold::server {
struct ServiceInternals {
  using Impl = Service::Impl;
};
}  // namespace rold::server

namespace {

using namespace rold;
using server::detail::WorkerPool;
using Impl = server::ServiceInternals::Impl;

constexpr dds_entity_t kChunkWriter = 0x7ff00001, kEncodeWriter = 0x7ff00002, kLatentsWriter = 0x7ff00003,
                       kActWriter = 0x7ff00004;

struct Reply {
  dds_entity_t writer = 0;
  std::string client;
  uint64_t request_id = 0;
  int32_t code = 0;
  bool last = false;  // fetch: last_in_reply; latents: end_of_stream; encode, act: true
};

std::mutex g_mu;
std::vector<Reply> g_replies;

bool known_code(int32_t c) { return c >= rold_dds_ERR_OK && c <= rold_dds_ERR_INTERNAL; }

void record(dds_entity_t writer, const void* data) {
  Reply r;
  r.writer = writer;
  if (writer == kChunkWriter) {
    const auto* c = static_cast<const rold_dds_FetchChunk*>(data);
    r = {writer, c->client_id, c->request_id, c->code, c->last_in_reply};
    if (c->code == rold_dds_ERR_OK) FUZZ_CHECK(c->crc32c == shards::crc32c(c->data._buffer, c->data._length));
  } else if (writer == kEncodeWriter) {
    const auto* e = static_cast<const rold_dds_EncodeReply*>(data);
    r = {writer, e->client_id, e->request_id, e->code, true};
    if (e->code == rold_dds_ERR_OK) {
      FUZZ_CHECK(e->mean._length == e->batch * e->dz);
      for (uint32_t i = 0; i < e->mean._length; ++i) FUZZ_CHECK(std::isfinite(e->mean._buffer[i]));
    }
  } else if (writer == kLatentsWriter) {
    const auto* b = static_cast<const rold_dds_LatentsBatch*>(data);
    r = {writer, b->client_id, b->request_id, b->code, b->end_of_stream};
  } else if (writer == kActWriter) {
    const auto* a = static_cast<const rold_dds_ActReply*>(data);
    r = {writer, a->client_id, a->request_id, a->code, true};
    if (a->code == rold_dds_ERR_OK)
      for (uint32_t i = 0; i < a->actions._length; ++i) FUZZ_CHECK(std::isfinite(a->actions._buffer[i]));
  } else {
    FUZZ_CHECK(!"a reply on a writer the handlers do not own");
  }
  FUZZ_CHECK(known_code(r.code));
  std::lock_guard<std::mutex> lock(g_mu);
  g_replies.push_back(std::move(r));
}

// The bytes, read front to back; past the end everything is zero or empty.
class Bytes {
 public:
  Bytes(const uint8_t* p, size_t n) : p_(p), n_(n) {}
  uint64_t number(int bytes) {
    uint64_t v = 0;
    for (int i = 0; i < bytes; ++i) v |= uint64_t{next()} << (8 * i);
    return v;
  }
  std::string text() {
    std::string s(next() % 48, '\0');
    for (char& c : s) c = static_cast<char>(next());
    return s.c_str();  // as a DDS string: up to its first NUL
  }
  std::vector<float> floats() {
    std::vector<float> v(number(2) % 2048);
    for (float& x : v) {
      const uint8_t b = next();
      x = b == 0xff ? NAN : static_cast<float>(static_cast<int8_t>(b)) / 64.0f;  // mostly in range, some NaN
    }
    return v;
  }

 private:
  uint8_t next() { return i_ < n_ ? p_[i_++] : 0; }
  const uint8_t* p_;
  size_t n_, i_ = 0;
};

dds_sequence_float seq(std::vector<float>& v) { return server::detail::seq_view(v); }

struct Fixture {
  std::string root, ata, act;  // the checkpoint ids: an encoder (fetch, encode, latents), a policy (act)
  std::unique_ptr<Impl> impl;
  Fixture() {
    root = (std::filesystem::temp_directory_path() / ("rold-fuzz-server-" + std::to_string(::getpid()))).string();
    std::filesystem::remove_all(root);
    for (trainer::ModelKind kind : {trainer::ModelKind::kAta, trainer::ModelKind::kAct}) {
      auto cfg = trainer::ModelConfig::preset_config("tiny", kind).value();
      cfg.d = 32;
      cfg.heads = 2;
      cfg.enc_layers = cfg.cond_layers = cfg.dec_layers = cfg.den_layers = 1;
      cfg.dz = 8;
      cfg.h = 4;
      cfg.F = 16;
      cfg.T = 8;
      const std::string run = kind == trainer::ModelKind::kAta ? "ata" : "act";
      const std::string dir = root + "/" + run + "/" + trainer::checkpoint_name(10);
      std::filesystem::create_directories(dir);
      auto model = trainer::Model<float>::create(cfg, 1);
      FUZZ_CHECK(model.ok());
      FUZZ_CHECK(trainer::save_model(dir + "/" + trainer::kModelFile, *model.value()).ok());
      FUZZ_CHECK(trainer::write_checkpoint_state(dir, {{"step", 10}, {"val_loss", 0.25}}, {trainer::kModelFile}).ok());
      (kind == trainer::ModelKind::kAta ? ata : act) = run + "/" + trainer::checkpoint_name(10);
    }
    server::ServiceOptions o;
    o.checkpoints_dir = root;
    o.shards_dir = root;  // no shard set in it: latents requests get their error
    o.log = false;
    impl = std::make_unique<Impl>(o);
    std::vector<std::string> problems;
    impl->catalog.scan(&problems);
    FUZZ_CHECK(impl->catalog.find(ata).has_value() && impl->catalog.find(act).has_value());
    impl->w_chunk = kChunkWriter;
    impl->w_encode = kEncodeWriter;
    impl->w_latents = kLatentsWriter;
    impl->w_act = kActWriter;
  }
  ~Fixture() { std::filesystem::remove_all(root); }
};

}  // namespace

extern "C" dds_return_t __wrap_dds_write(dds_entity_t writer, const void* data) {
  record(writer, data);
  return DDS_RETCODE_OK;
}

namespace rold::fuzz {

// Requests of each type in the layout LLVMFuzzerTestOneInput reads; the encode and act ones
// fit the fixture's models (h 4, A 7, F 16, T 8, one image token, no state), so that the
// mutations start from requests that succeed.
std::vector<std::string> server_request_seeds() {
  auto text = [](const std::string& t) { return std::string(1, static_cast<char>(t.size())) + t; };
  auto u64 = [](uint64_t v) { return std::string(reinterpret_cast<const char*>(&v), 8); };
  auto floats = [](uint16_t n, char value) {
    return std::string(reinterpret_cast<const char*>(&n), 2) + std::string(n, value);
  };
  const std::string head = text("client") + u64(0x0102030405060708) + text("");  // the fixture's checkpoint
  std::vector<std::string> out;
  for (const char* file : {"model.safetensors", "state.json", "nope"})
    out.push_back(std::string(1, 0) + head + text(file) + std::string(4, '\0') + std::string("\x02\0\0\0", 4));
  out.push_back(std::string(1, 1) + head + std::string(1, 1) + floats(28, 0x20) + floats(0, 0) + floats(16, 0x10) +
                floats(0, 0) + floats(8, 0x08));
  out.push_back(std::string(1, 2) + head + text("") + text("lift") + std::string("\x10\0", 2) + std::string(1, 1) +
                std::string(4, '\0') + u64(3));
  for (const char* sampler : {"", "ddim", "ode"})
    out.push_back(std::string(1, 3) + head + text(sampler) + std::string(1, 2) + std::string(1, 1) + u64(7) +
                  floats(16, 0x10) + floats(0, 0) + floats(8, 0x08));
  return out;
}

}  // namespace rold::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static Fixture fx;
  Impl& impl = *fx.impl;
  impl.pool = std::make_unique<WorkerPool>(1, 8);
  {
    std::lock_guard<std::mutex> lock(g_mu);
    g_replies.clear();
  }
  Bytes b(data, size);
  const int kind = static_cast<int>(b.number(1) % 4);
  std::string client = b.text();
  const uint64_t rid = b.number(8);
  std::string ckpt = b.text();
  if (ckpt.empty()) ckpt = kind == 3 ? fx.act : fx.ata;  // most requests name a real checkpoint
  dds_entity_t expect_writer = 0;
  switch (kind) {
    case 0: {
      std::string file = b.text();
      rold_dds_FetchRequest r{client.data(), rid, ckpt.data(), file.data(), static_cast<uint32_t>(b.number(4)),
                              static_cast<uint32_t>(b.number(4) % 40)};
      impl.on_fetch(r);
      expect_writer = kChunkWriter;
      break;
    }
    case 1: {
      const uint32_t batch = static_cast<uint32_t>(b.number(1) % 5);
      std::vector<float> actions = b.floats(), mask = b.floats(), img = b.floats(), state = b.floats(),
                         lang = b.floats();
      rold_dds_EncodeRequest r{client.data(), rid, ckpt.data(), batch, seq(actions), seq(mask), seq(img),
                               seq(state), seq(lang)};
      impl.on_encode(r);
      expect_writer = kEncodeWriter;
      break;
    }
    case 2: {
      std::string set = b.text(), subset = b.text();
      char* subsets[1] = {subset.data()};
      uint64_t episodes[2] = {b.number(2), b.number(2)};
      rold_dds_LatentsRequest r{};
      r.client_id = client.data();
      r.request_id = rid;
      r.checkpoint_id = ckpt.data();
      r.shard_set = set.data();
      r.subsets._length = r.subsets._maximum = subset.empty() ? 0 : 1;
      r.subsets._buffer = subsets;
      r.n = static_cast<uint32_t>(b.number(2));
      r.episodes._length = r.episodes._maximum = static_cast<uint32_t>(b.number(1) % 3);
      r.episodes._buffer = episodes;
      r.seed = b.number(8);
      impl.on_latents(r);
      expect_writer = kLatentsWriter;
      break;
    }
    default: {
      std::string sampler = b.text();
      const uint32_t steps = static_cast<uint32_t>(b.number(1));
      const bool has_seed = b.number(1) & 1;
      const uint64_t seed = b.number(8);
      std::vector<float> img = b.floats(), state = b.floats(), lang = b.floats();
      rold_dds_ActRequest r{client.data(), rid, ckpt.data(), sampler.data(), steps, has_seed, seed,
                            seq(img), seq(state), seq(lang)};
      impl.on_act(r);
      expect_writer = kActWriter;
      break;
    }
  }
  impl.pool->shutdown();  // runs what was queued, then joins
  std::lock_guard<std::mutex> lock(g_mu);
  if (Impl::bad_id(client)) {
    FUZZ_CHECK(g_replies.empty());  // nowhere to send a reply
    return 0;
  }
  FUZZ_CHECK(!g_replies.empty());
  for (size_t i = 0; i < g_replies.size(); ++i) {
    const Reply& r = g_replies[i];
    FUZZ_CHECK(r.writer == expect_writer && r.client == client && r.request_id == rid);
    FUZZ_CHECK(r.last == (i + 1 == g_replies.size()) || expect_writer == kChunkWriter);
  }
  FUZZ_CHECK(g_replies.back().last);
  return 0;
}
