// The clocks and order statistics of the benches: every figure `rold bench` prints is a
// median or a quantile of runs timed on one of these clocks.
#pragma once

#include <chrono>
#include <vector>

namespace rold::bench {

using Clock = std::chrono::steady_clock;

// ---- clocks ---------------------------------------------------------------------------

// Wall seconds since t0 (steady clock).
double seconds_since(Clock::time_point t0);
// Wall milliseconds since t0 (steady clock).
double ms_since(Clock::time_point t0);
// CPU seconds of this process (user + system): robust to other load on a shared machine.
double cpu_seconds();
// The current time in milliseconds on the process CPU clock (cpu) or the steady clock.
double now_ms(bool cpu);

// ---- order statistics -----------------------------------------------------------------

// The upper median of the runs (v[n / 2] of the sorted v); v must not be empty.
double median(std::vector<double> v);
// The q-quantile (0..1) of v, nearest rank; 0 for an empty v.
double quantile(std::vector<double> v, double q);

}  // namespace rold::bench
