// `rold bench serve`: a `rold serve` child process on a private domain and partition over
// loopback, measured with the client library: encode round trips (one window, 256 windows),
// fetch round trips of one 60 KiB chunk,
// Cyclone's own round trip for a 4 KiB payload (ping-pong with an echo child process),
// streamed latents/s, act latency (DDIM-50, ODE), and 16 concurrent clients. Figures are
// printed, not asserted (docs/server.md).
#pragma once

#include <cstdint>
#include <string>

#include "rold/shards/status.h"

namespace rold::bench {

struct ServeBenchOptions {
  std::string checkpoints;  // "" = an untrained ATA and LPG of `preset` in a scratch directory
  std::string encode_id;    // checkpoint id for encode and latents (with checkpoints)
  std::string act_id;       // policy checkpoint id for act (with checkpoints)
  std::string shards;       // the server's --shards root, for latents/s ("" = not measured)
  std::string shard_set;    // shard set under `shards` for latents
  std::string preset = "tiny";
  int clients = 16;         // concurrent clients
  int samples = 100;        // round trips per sequential figure
  double seconds = 5;       // duration of the concurrent phase
  uint32_t latents = 4096;  // latents per stream
  // DDS Security: `rold security init` material in the scratch directory, the server as
  // `server`, every client as identity client1 (ids client1/bench-*); no ping-pong then
  // (Cyclone 0.10 has no unsecured participant in a process with a secured one).
  bool security = false;
};

// Runs the bench and prints its figures to stdout. The children are this binary
// (/proc/self/exe) as `rold serve ...` and `rold bench serve --echo --domain D --partition P`:
// the caller must be the rold binary. The caller shuts DDS down (server::shutdown_dds).
Status run_serve_bench(ServeBenchOptions options);

// The ping-pong's echo side on (domain, partition): every 4 KiB ping back as a pong, until
// the pinger has gone (or 10 minutes).
Status run_serve_echo(uint32_t domain, const std::string& partition);

}  // namespace rold::bench
