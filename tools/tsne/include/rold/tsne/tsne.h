// Barnes-Hut t-SNE (van der Maaten 2014): sparse input affinities from exact nearest
// neighbours (k = 3 * perplexity + 1, per-point bandwidth found by bisection on the entropy),
// repulsive forces from a quadtree with the Barnes-Hut criterion (tested for groups of up to
// 16 nearby points at once, so it holds for each of them), early exaggeration,
// momentum and per-coordinate gains on scikit-learn's schedule. O(N log N) per iteration
// after an O(N^2 dim) neighbour search.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "rold/shards/status.h"

namespace rold::tsne {

struct TsneOptions {
  double perplexity = 30.0;
  double theta = 0.5;  // Barnes-Hut angle; 0: every pair exactly, O(N^2) per iteration
  int iterations = 1000;
  int exaggeration_iterations = 250;  // early exaggeration (and momentum 0.5) this long
  double exaggeration = 12.0;
  double learning_rate = 0.0;  // <= 0: max(N / exaggeration / 4, 50), as scikit-learn's "auto"
  uint64_t seed = 1;
  int threads = 0;  // <= 0: hardware concurrency
};

struct TsneResult {
  std::vector<double> y;          // [N, 2]
  double kl = 0.0;                // KL(P || Q) at the end, Q from the same Barnes-Hut approximation
  double seconds = 0.0;           // all of run_tsne
  double affinity_seconds = 0.0;  // of which neighbours and P
};

// x is [n, dim] row-major. Needs n >= 2 and n - 1 >= 3 * perplexity; every value finite.
Result<TsneResult> run_tsne(const std::vector<float>& x, size_t n, size_t dim, const TsneOptions& options = {});

// ---- the parts, for tests --------------------------------------------------------------

// k nearest neighbours of every row (itself excluded) by exhaustive search: [n, k] indices
// and squared distances, nearest first, ties by index. Needs 1 <= k < n.
struct Neighbours {
  size_t k = 0;
  std::vector<int> index;  // [n, k]
  std::vector<double> d2;  // [n, k]
};
Neighbours nearest_neighbours(const std::vector<float>& x, size_t n, size_t dim, size_t k, int threads);

// dC/dy [n, 2] of KL(P || Q) at the embedding y [n, 2], with P as run_tsne builds it from x
// and the repulsion from the same Barnes-Hut walk with theta (0: every pair exactly).
std::vector<double> kl_gradient(const std::vector<float>& x, size_t n, size_t dim, const std::vector<double>& y,
                                double perplexity, double theta, int threads = 1);

// Exact KL(P || Q) of an embedding with the same sparse P, Q over all pairs (O(n^2)).
double exact_kl(const std::vector<float>& x, size_t n, size_t dim, const std::vector<double>& y, double perplexity);

}  // namespace rold::tsne
