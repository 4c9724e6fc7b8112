/* An independent client of `rold serve`, written from server/PROTOCOL.md alone: plain C over
 * Cyclone's C API and the types idlc generates from server/idl/rold.idl, no rold library.
 *
 *   independent_participant DOMAIN PARTITION [--security DIR --identity NAME]
 *                           [--checkpoint ID] [--timeout-ms N] [--client-id ID]
 *                           [--spy PARTITION]... [--listen-ms N [--until FILE]]
 *
 * With --security it writes its requests and reads its replies in its identity's partition
 * PARTITION.id.NAME (PROTOCOL.md, "Security"), its client_id is NAME/independent-PID unless
 * --client-id says otherwise (a request under another identity's id: the server drops it).
 * Each --spy makes readers of every reply topic in that partition, unfiltered, at the start
 * (access control may refuse them: "created": false); after the encode exchange it says
 * "listening" on stderr and counts what they receive for --listen-ms, or until FILE exists.
 *
 * It joins late and reads the catalog (TRANSIENT_LOCAL), learns the chosen checkpoint's shapes
 * from the config in the header of its model.safetensors (fetched by chunks, each CRC-32C
 * checked), sends one valid EncodeRequest (batch 1, a window whose values are printed) and one
 * with an actions tensor a float short, and prints one JSON object with what it got. Without a
 * catalog entry it still sends both requests (for an id given by --checkpoint) and reports
 * what came back: the check that a participant without credentials gets nothing. Exit 0 when
 * it ran to the end, 1 on bad arguments, 2 when DDS refused an entity. */
#include <inttypes.h>
#include <math.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <dds/dds.h>

#include "rold.h"

#define MAX_CATALOG 64
#define MAX_SPIES 4
#define SETTLE_MS 500 /* the catalog is complete when no new entry came for this long */

static const char* kPlugins = "/usr/lib/x86_64-linux-gnu/libddsc0debian";

typedef struct {
  int h, A, n_img, F, S, T;
  bool obs_agnostic, task_aware;
} Shapes;

static int64_t now_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

static void sleep_ms(int ms) {
  struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
  nanosleep(&ts, NULL);
}

static dds_entity_t check(dds_entity_t e, const char* what) {
  if (e < 0) {
    fprintf(stderr, "independent_participant: %s: %s\n", what, dds_strretcode(e));
    exit(2);
  }
  return e;
}

/* CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), bit by bit: PROTOCOL.md, "Fetch". */
static uint32_t crc32c(const uint8_t* p, size_t n) {
  uint32_t c = 0xFFFFFFFFu;
  for (size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0x82F63B78u & (0u - (c & 1u)));
  }
  return ~c;
}

/* Every reply type starts with `char* client_id`: one topic filter keeps our own replies. */
static bool own_reply(const void* sample, void* arg) {
  const char* id = *(char* const*)sample;
  return id != NULL && strcmp(id, (const char*)arg) == 0;
}

static void add_security(dds_qos_t* q, const char* dir, const char* identity) {
  char buf[1024];
#define PROP(name, fmt, ...)                     \
  do {                                           \
    snprintf(buf, sizeof buf, fmt, __VA_ARGS__); \
    dds_qset_prop(q, name, buf);                 \
  } while (0)
  PROP("dds.sec.auth.library.path", "%s/libdds_security_auth.so", kPlugins);
  dds_qset_prop(q, "dds.sec.auth.library.init", "init_authentication");
  dds_qset_prop(q, "dds.sec.auth.library.finalize", "finalize_authentication");
  PROP("dds.sec.auth.identity_ca", "file:%s/ca.pem", dir);
  PROP("dds.sec.auth.identity_certificate", "file:%s/%s.pem", dir, identity);
  PROP("dds.sec.auth.private_key", "file:%s/%s.key", dir, identity);
  PROP("dds.sec.access.library.path", "%s/libdds_security_ac.so", kPlugins);
  dds_qset_prop(q, "dds.sec.access.library.init", "init_access_control");
  dds_qset_prop(q, "dds.sec.access.library.finalize", "finalize_access_control");
  PROP("dds.sec.access.permissions_ca", "file:%s/ca.pem", dir);
  PROP("dds.sec.access.governance", "file:%s/governance.p7s", dir);
  PROP("dds.sec.access.permissions", "file:%s/permissions.p7s", dir);
  PROP("dds.sec.crypto.library.path", "%s/libdds_security_crypto.so", kPlugins);
  dds_qset_prop(q, "dds.sec.crypto.library.init", "init_crypto");
  dds_qset_prop(q, "dds.sec.crypto.library.finalize", "finalize_crypto");
#undef PROP
}

/* QoS of PROTOCOL.md, "Topics and QoS": reliable (10 s), catalog transient-local keep-all,
 * requests and replies volatile keep-all. */
static dds_qos_t* qos(bool transient_local) {
  dds_qos_t* q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(10));
  dds_qset_history(q, DDS_HISTORY_KEEP_ALL, 0);
  dds_qset_durability(q, transient_local ? DDS_DURABILITY_TRANSIENT_LOCAL : DDS_DURABILITY_VOLATILE);
  return q;
}

typedef struct {
  dds_entity_t participant, pub, sub;
  const char* client_id;
} Dds;

static dds_entity_t reader(Dds* d, const dds_topic_descriptor_t* desc, const char* name, bool own, bool tl) {
  dds_entity_t t = check(dds_create_topic(d->participant, desc, name, NULL, NULL), name);
  if (own) dds_set_topic_filter_and_arg(t, own_reply, (void*)d->client_id);
  dds_qos_t* q = qos(tl);
  dds_entity_t r = check(dds_create_reader(d->sub, t, q, NULL), name);
  dds_delete_qos(q);
  return r;
}

static dds_entity_t writer(Dds* d, const dds_topic_descriptor_t* desc, const char* name) {
  dds_entity_t t = check(dds_create_topic(d->participant, desc, name, NULL, NULL), name);
  dds_qos_t* q = qos(false);
  dds_entity_t w = check(dds_create_writer(d->pub, t, q, NULL), name);
  dds_delete_qos(q);
  return w;
}

/* Takes one sample into *out (a loan, returned by the caller) within timeout_ms. */
static bool take_one(dds_entity_t r, int64_t deadline, void** sample) {
  dds_sample_info_t info;
  for (;;) {
    void* s[1] = {NULL};
    dds_return_t n = dds_take(r, s, &info, 1, 1);
    if (n > 0 && info.valid_data) {
      *sample = s[0];
      return true;
    }
    if (n > 0) dds_return_loan(r, s, n);
    if (now_ms() >= deadline) return false;
    if (n <= 0) sleep_ms(5);
  }
}

static void json_string(const char* s) {
  putchar('"');
  for (; s && *s; ++s) {
    if (*s == '"' || *s == '\\')
      printf("\\%c", *s);
    else if ((unsigned char)*s < 0x20)
      printf("\\u%04x", *s);
    else
      putchar(*s);
  }
  putchar('"');
}

static void json_floats(const char* key, const float* v, uint32_t n) {
  printf("\"%s\": [", key);
  for (uint32_t i = 0; i < n; ++i) printf("%s%.9g", i ? ", " : "", v[i]);
  printf("]");
}

/* The integer or boolean after \"key\": in the header (the config is a JSON string in the
 * header's JSON, so its quotes are escaped). */
static bool config_value(const char* header, const char* key, int* out) {
  char pat[64];
  snprintf(pat, sizeof pat, "\\\"%s\\\":", key);
  const char* p = strstr(header, pat);
  if (!p) return false;
  p += strlen(pat);
  if (strncmp(p, "true", 4) == 0)
    *out = 1;
  else if (strncmp(p, "false", 5) == 0)
    *out = 0;
  else
    *out = (int)strtol(p, NULL, 10);
  return true;
}

/* Chunks 0..n-1 of a file into buf (n * CHUNK_BYTES bytes); returns the bytes received or -1. */
static int64_t fetch_prefix(Dds* d, dds_entity_t w, dds_entity_t r, const char* ckpt, const char* file, uint32_t n,
                            uint8_t* buf, int64_t timeout_ms, int* crc_errors) {
  static uint64_t rid = 100;
  rold_dds_FetchRequest req = {(char*)d->client_id, ++rid, (char*)ckpt, (char*)file, 0, n};
  if (dds_write(w, &req) < 0) return -1;
  int64_t got = 0, deadline = now_ms() + timeout_ms;
  for (;;) {
    void* s;
    if (!take_one(r, deadline, &s)) return -1;
    const rold_dds_FetchChunk* c = s;
    bool last = c->last_in_reply, ours = c->request_id == rid;
    if (ours && c->code == rold_dds_ERR_OK && c->index < n) {
      if (crc32c(c->data._buffer, c->data._length) != c->crc32c) ++*crc_errors;
      memcpy(buf + (size_t)c->index * rold_dds_CHUNK_BYTES, c->data._buffer, c->data._length);
      got += c->data._length;
    } else if (ours) {
      fprintf(stderr, "independent_participant: fetch error %d: %s\n", (int)c->code, c->message);
      last = true;
      got = -1;
    }
    dds_return_loan(r, &s, 1);
    if (ours && last) return got;
  }
}

/* The shapes of the checkpoint's model: PROTOCOL.md, "Encode" (the safetensors header starts
 * with its length, u64 little-endian; docs/checkpoints.md). */
static bool read_shapes(Dds* d, dds_entity_t w, dds_entity_t r, const char* ckpt, int64_t timeout_ms, Shapes* out,
                        int* chunks, int* crc_errors) {
  uint32_t n = 1;
  for (int attempt = 0; attempt < 2; ++attempt) {
    uint8_t* buf = calloc(n, rold_dds_CHUNK_BYTES);
    int64_t got = fetch_prefix(d, w, r, ckpt, "model.safetensors", n, buf, timeout_ms, crc_errors);
    uint64_t len = 0;
    for (int i = 7; i >= 0 && got >= 8; --i) len = (len << 8) | buf[i];
    if (got >= 8 && (int64_t)(8 + len) <= got) {
      buf[8 + len - 1] = '\0'; /* the header's closing brace: the values end before it */
      const char* hdr = (const char*)buf + 8;
      int oa = 0, ta = 0;
      bool ok = config_value(hdr, "h", &out->h) && config_value(hdr, "A", &out->A) &&
                config_value(hdr, "n_img", &out->n_img) && config_value(hdr, "F", &out->F) &&
                config_value(hdr, "S", &out->S) && config_value(hdr, "T", &out->T) &&
                config_value(hdr, "obs_agnostic", &oa) && config_value(hdr, "task_aware", &ta);
      out->obs_agnostic = oa;
      out->task_aware = ta;
      *chunks += (int)n;
      free(buf);
      return ok;
    }
    free(buf);
    if (got < 8) return false;
    *chunks += (int)n;
    n = (uint32_t)((8 + len + rold_dds_CHUNK_BYTES - 1) / rold_dds_CHUNK_BYTES);
  }
  return false;
}

static void fill(float* v, uint32_t n, float scale, float phase) {
  for (uint32_t i = 0; i < n; ++i) v[i] = scale * sinf(0.37f * (float)i + phase);
}

static dds_sequence_float seq(float* v, uint32_t n) {
  dds_sequence_float s = {n, n, v, false};
  return s;
}

int main(int argc, char** argv) {
  if (argc < 3) {
    fprintf(stderr,
            "usage: independent_participant DOMAIN PARTITION [--security DIR --identity NAME] "
            "[--checkpoint ID] [--timeout-ms N]\n");
    return 1;
  }
  uint32_t domain = (uint32_t)strtoul(argv[1], NULL, 10);
  const char *partition = argv[2], *security = NULL, *identity = "client1", *want = NULL, *forced_id = NULL,
             *until = NULL;
  const char* spy_partitions[MAX_SPIES];
  int n_spies = 0;
  int64_t timeout_ms = 10000, listen_ms = 0;
  for (int i = 3; i + 1 < argc; i += 2) {
    if (strcmp(argv[i], "--client-id") == 0)
      forced_id = argv[i + 1];
    else if (strcmp(argv[i], "--spy") == 0 && n_spies < MAX_SPIES)
      spy_partitions[n_spies++] = argv[i + 1];
    else if (strcmp(argv[i], "--listen-ms") == 0)
      listen_ms = strtoll(argv[i + 1], NULL, 10);
    else if (strcmp(argv[i], "--until") == 0)
      until = argv[i + 1];
    else if (strcmp(argv[i], "--security") == 0)
      security = argv[i + 1];
    else if (strcmp(argv[i], "--identity") == 0)
      identity = argv[i + 1];
    else if (strcmp(argv[i], "--checkpoint") == 0)
      want = argv[i + 1];
    else if (strcmp(argv[i], "--timeout-ms") == 0)
      timeout_ms = strtoll(argv[i + 1], NULL, 10);
    else
      return fprintf(stderr, "independent_participant: unknown flag %s\n", argv[i]), 1;
  }

  /* PROTOCOL.md, "Transport": loopback only, no multicast, unicast discovery on 127.0.0.1. */
  const char* xml =
      "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
      "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
      "<MaxAutoParticipantIndex>60</MaxAutoParticipantIndex><Peers><Peer address=\"127.0.0.1\"/></Peers>"
      "</Discovery></Domain></CycloneDDS>";
  check(dds_create_domain(domain, xml), "dds_create_domain");
  dds_qos_t* pq = dds_create_qos();
  if (security) add_security(pq, security, identity);
  char client_id[300], own[300];
  if (forced_id)
    snprintf(client_id, sizeof client_id, "%s", forced_id);
  else if (security)
    snprintf(client_id, sizeof client_id, "%s/independent-%ld", identity, (long)getpid());
  else
    snprintf(client_id, sizeof client_id, "independent-%ld", (long)getpid());
  /* PROTOCOL.md, "Security": requests and replies in the identity's own partition. */
  if (security)
    snprintf(own, sizeof own, "%s.id.%s", partition, identity);
  else
    snprintf(own, sizeof own, "%s", partition);
  Dds d = {check(dds_create_participant(domain, pq, NULL), "dds_create_participant"), 0, 0, client_id};
  dds_delete_qos(pq);
  pq = dds_create_qos();
  dds_qset_partition1(pq, own);
  d.pub = check(dds_create_publisher(d.participant, pq, NULL), "publisher");
  d.sub = check(dds_create_subscriber(d.participant, pq, NULL), "subscriber");
  dds_qset_partition1(pq, partition);
  dds_entity_t sub_public = check(dds_create_subscriber(d.participant, pq, NULL), "subscriber");
  dds_delete_qos(pq);

  /* Spies: unfiltered readers of the replies in other partitions, made before the server
   * answers anyone. Access control may refuse them (then "created": false). */
  static const dds_topic_descriptor_t* spy_desc[3] = {&rold_dds_FetchChunk_desc, &rold_dds_EncodeReply_desc,
                                                      &rold_dds_ActReply_desc};
  static const char* spy_topic[3] = {"rold_fetch_chunk", "rold_encode_reply", "rold_act_reply"};
  dds_entity_t spy_reader[MAX_SPIES][3];
  const char* spy_error[MAX_SPIES];
  for (int k = 0; k < n_spies; ++k) {
    spy_error[k] = NULL;
    dds_qos_t* sq = dds_create_qos();
    dds_qset_partition1(sq, spy_partitions[k]);
    dds_entity_t spy_sub = dds_create_subscriber(d.participant, sq, NULL);
    dds_delete_qos(sq);
    for (int t = 0; t < 3; ++t) {
      spy_reader[k][t] = -1;
      if (spy_sub < 0) {
        spy_error[k] = dds_strretcode(spy_sub);
        continue;
      }
      dds_entity_t topic = check(dds_create_topic(d.participant, spy_desc[t], spy_topic[t], NULL, NULL), "spy topic");
      dds_qos_t* q = qos(false);
      spy_reader[k][t] = dds_create_reader(spy_sub, topic, q, NULL);
      dds_delete_qos(q);
      if (spy_reader[k][t] < 0) spy_error[k] = dds_strretcode(spy_reader[k][t]);
    }
  }
  Dds pub_d = d;
  pub_d.sub = sub_public;
  dds_entity_t r_catalog = reader(&pub_d, &rold_dds_CheckpointInfo_desc, "rold_catalog", false, true);
  dds_entity_t r_chunk = reader(&d, &rold_dds_FetchChunk_desc, "rold_fetch_chunk", true, false);
  dds_entity_t r_encode = reader(&d, &rold_dds_EncodeReply_desc, "rold_encode_reply", true, false);
  dds_entity_t w_fetch = writer(&d, &rold_dds_FetchRequest_desc, "rold_fetch_request");
  dds_entity_t w_encode = writer(&d, &rold_dds_EncodeRequest_desc, "rold_encode_request");

  /* Volatile requests and replies: wait until the server matched all of them. */
  int64_t t0 = now_ms(), deadline = t0 + timeout_ms;
  bool matched = false;
  while (!matched && now_ms() < deadline) {
    dds_publication_matched_status_t pm;
    dds_subscription_matched_status_t sm;
    matched = true;
    for (int i = 0; i < 2; ++i) {
      dds_get_publication_matched_status(i ? w_encode : w_fetch, &pm);
      matched = matched && pm.current_count > 0;
    }
    dds_entity_t rs[] = {r_catalog, r_chunk, r_encode};
    for (int i = 0; i < 3; ++i) {
      dds_get_subscription_matched_status(rs[i], &sm);
      matched = matched && sm.current_count > 0;
    }
    if (!matched) sleep_ms(10);
  }
  int64_t match_ms = now_ms() - t0;

  /* The catalog: every entry the server published before we joined. Unmatched, keep looking
   * until the deadline (a sample must not arrive anyway). */
  static char ids[MAX_CATALOG][257];
  int n_catalog = 0;
  printf("{\"client_id\": \"%s\", \"matched\": %s, \"match_ms\": %" PRId64 ", \"catalog\": [", client_id,
         matched ? "true" : "false", match_ms);
  for (int64_t idle_until = matched ? now_ms() + SETTLE_MS : deadline;;) {
    void* s;
    if (!take_one(r_catalog, idle_until, &s)) break;
    const rold_dds_CheckpointInfo* c = s;
    printf("%s{\"id\": ", n_catalog ? ", " : "");
    json_string(c->id);
    printf(", \"model_kind\": ");
    json_string(c->model_kind);
    printf(", \"preset\": ");
    json_string(c->preset);
    printf(", \"step\": %lld, \"size\": %llu, \"sha256\": ", (long long)c->step, (unsigned long long)c->size);
    json_string(c->sha256);
    printf(", \"files\": [");
    for (uint32_t i = 0; i < c->files._length; ++i) {
      const rold_dds_FileEntry* f = &c->files._buffer[i];
      printf("%s{\"name\": ", i ? ", " : "");
      json_string(f->name);
      printf(", \"size\": %llu, \"sha256\": ", (unsigned long long)f->size);
      json_string(f->sha256);
      printf(", \"chunk_count\": %u}", f->chunk_count);
    }
    printf("]}");
    if (n_catalog < MAX_CATALOG) snprintf(ids[n_catalog], sizeof ids[0], "%s", c->id);
    ++n_catalog;
    dds_return_loan(r_catalog, &s, 1);
    if (matched) idle_until = now_ms() + SETTLE_MS;
  }
  printf("]");
  const char* ckpt = want ? want : (n_catalog > 0 ? ids[0] : "none");
  bool listed = false;
  for (int i = 0; i < n_catalog && i < MAX_CATALOG; ++i) listed = listed || strcmp(ids[i], ckpt) == 0;
  printf(", \"checkpoint\": ");
  json_string(ckpt);

  /* Shapes from the checkpoint itself; without a catalog entry nothing to fetch: then the
   * valid request is a batch of one empty window (any reply at all would be a leak). */
  Shapes sh = {0};
  int chunks = 0, crc_errors = 0;
  bool shapes = listed && read_shapes(&d, w_fetch, r_chunk, ckpt, timeout_ms, &sh, &chunks, &crc_errors);
  printf(", \"fetch\": {\"chunks\": %d, \"crc_errors\": %d, \"shapes\": %s}", chunks, crc_errors,
         shapes ? "true" : "false");
  if (shapes)
    printf(", \"config\": {\"h\": %d, \"A\": %d, \"n_img\": %d, \"F\": %d, \"S\": %d, \"T\": %d}", sh.h, sh.A, sh.n_img,
           sh.F, sh.S, sh.T);
  uint32_t n_act = (uint32_t)(sh.h * sh.A);
  uint32_t n_img = !sh.obs_agnostic ? (uint32_t)(sh.n_img * sh.F) : 0, n_state = !sh.obs_agnostic ? (uint32_t)sh.S : 0;
  uint32_t n_lang = sh.task_aware ? (uint32_t)sh.T : 0; /* else optional: the server uses zeros */
  float* actions = calloc(n_act + 1, sizeof(float));
  float* img = calloc(n_img + 1, sizeof(float));
  float* state = calloc(n_state + 1, sizeof(float));
  float* lang = calloc(n_lang + 1, sizeof(float));
  fill(actions, n_act, 0.9f, 0.1f); /* normalized actions, in [-1, 1] */
  fill(img, n_img, 1.5f, 0.7f);
  fill(state, n_state, 0.5f, 1.3f);
  fill(lang, n_lang, 0.2f, 2.1f);
  printf(", \"window\": {");
  json_floats("actions", actions, n_act);
  printf(", ");
  json_floats("img", img, n_img);
  printf(", ");
  json_floats("state", state, n_state);
  printf(", ");
  json_floats("lang", lang, n_lang);
  printf("}");

  rold_dds_EncodeRequest req = {
      client_id,        1, (char*)ckpt, 1, seq(actions, n_act), seq(NULL, 0), seq(img, n_img), seq(state, n_state),
      seq(lang, n_lang)};
  check(dds_write(w_encode, &req), "dds_write encode");
  /* Malformed: one action float short, documented as ERR_BAD_REQUEST. */
  req.request_id = 2;
  req.actions._length = req.actions._maximum = n_act > 0 ? n_act - 1 : 0;
  check(dds_write(w_encode, &req), "dds_write encode");

  int replies = 0;
  bool have[2] = {false, false};
  for (int64_t end = now_ms() + timeout_ms; !(have[0] && have[1]);) {
    void* s;
    if (!take_one(r_encode, end, &s)) break;
    const rold_dds_EncodeReply* r = s;
    ++replies;
    if (r->request_id == 1 || r->request_id == 2) {
      int k = (int)r->request_id - 1;
      have[k] = true;
      printf(", \"%s\": {\"code\": %d, \"message\": ", k ? "malformed" : "encode", (int)r->code);
      json_string(r->message);
      printf(", \"batch\": %u, \"dz\": %u, ", r->batch, r->dz);
      json_floats("mean", r->mean._buffer, r->mean._length);
      printf(", ");
      json_floats("logvar", r->logvar._buffer, r->logvar._length);
      printf("}");
    }
    dds_return_loan(r_encode, &s, 1);
  }
  printf(", \"encode_replies\": %d", replies);

  /* What the spies received while the test's other client worked: samples, and how many of
   * them were addressed to another client_id than ours. */
  if (n_spies > 0) {
    fprintf(stderr, "listening\n");
    fflush(stderr);
  }
  int spy_samples[MAX_SPIES] = {0}, spy_foreign[MAX_SPIES] = {0};
  for (int64_t end = now_ms() + listen_ms; n_spies > 0 && now_ms() < end && !(until && access(until, F_OK) == 0);) {
    bool any = false;
    for (int k = 0; k < n_spies; ++k)
      for (int t = 0; t < 3; ++t) {
        if (spy_reader[k][t] < 0) continue;
        void* s[1] = {NULL};
        dds_sample_info_t info;
        dds_return_t n = dds_take(spy_reader[k][t], s, &info, 1, 1);
        if (n <= 0) continue;
        any = true;
        if (info.valid_data) {
          ++spy_samples[k];
          const char* id = *(char* const*)s[0];
          if (!id || strcmp(id, client_id) != 0) ++spy_foreign[k];
        }
        dds_return_loan(spy_reader[k][t], s, n);
      }
    if (!any) sleep_ms(5);
  }
  printf(", \"spies\": [");
  for (int k = 0; k < n_spies; ++k) {
    printf("%s{\"partition\": ", k ? ", " : "");
    json_string(spy_partitions[k]);
    printf(", \"created\": %s, \"error\": ", spy_error[k] ? "false" : "true");
    json_string(spy_error[k] ? spy_error[k] : "");
    printf(", \"samples\": %d, \"foreign\": %d}", spy_samples[k], spy_foreign[k]);
  }
  printf("]}\n");
  free(actions);
  free(img);
  free(state);
  free(lang);
  /* Every entity, the domain too: its threads stop before exit() cleans OpenSSL up (else a
   * secured run may crash at exit while encrypting a last message). */
  dds_delete(DDS_CYCLONEDDS_HANDLE);
  return 0;
}
