// Barnes-Hut t-SNE: exhaustive kNN -> sparse P; quadtree repulsion; gradient descent with
// momentum and gains on scikit-learn's schedule.
#include "rold/tsne/tsne.h"

#include <algorithm>
#include <atomic>
#include <cassert>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <thread>

namespace rold::tsne {
namespace {

// f(lo, hi) over [0, n) in chunks taken by `threads` threads in turn (about 8 per thread, at
// most 128 items). Each index is computed by one call whatever the thread count, so per-index
// results do not depend on it.
template <class F>
void parallel_for(size_t n, int threads, F&& f) {
  if (threads <= 1 || n < 64) {
    f(size_t(0), n);
    return;
  }
  const size_t grain = std::clamp(n / (8 * size_t(threads)), size_t(1), size_t(128));
  std::atomic<size_t> next{0};
  auto work = [&] {
    for (size_t lo; (lo = next.fetch_add(grain)) < n;) f(lo, std::min(n, lo + grain));
  };
  std::vector<std::thread> helpers;
  for (int t = 1; t < threads; ++t) helpers.emplace_back(work);
  work();
  for (auto& t : helpers) t.join();
}

// Sparse symmetric P in CSR form (row i: col[row[i]..row[i+1]) with values val).
struct SparseP {
  std::vector<size_t> row;
  std::vector<int> col;
  std::vector<double> val;
};

// p_{j|i} over row i's neighbours (squared distances d2, nearest first) with the Gaussian
// bandwidth found by bisection on beta = 1 / (2 sigma^2) so that the entropy is log(perplexity).
void conditional_p(const double* d2, size_t k, double perplexity, double* p) {
  const double target = std::log(perplexity), dmin = d2[0];
  double beta = 1.0, lo = 0.0, hi = std::numeric_limits<double>::max();
  for (int it = 0; it < 200; ++it) {
    double sum = 0, hsum = 0;
    for (size_t m = 0; m < k; ++m) {
      p[m] = std::exp(-beta * (d2[m] - dmin));  // shifted: same normalised p, no underflow
      sum += p[m];
      hsum += beta * (d2[m] - dmin) * p[m];
    }
    double h = std::log(sum) + hsum / sum;
    if (std::fabs(h - target) < 1e-5) break;
    if (h > target) {
      lo = beta;
      beta = hi == std::numeric_limits<double>::max() ? beta * 2 : (beta + hi) / 2;
    } else {
      hi = beta;
      beta = (beta + lo) / 2;
    }
  }
  double sum = std::accumulate(p, p + k, 0.0);
  for (size_t m = 0; m < k; ++m) p[m] /= sum;
}

// P as scikit-learn defines it: k = min(n - 1, floor(3 perplexity + 1)) neighbours,
// conditional p by bisection, p_ij = (p_{j|i} + p_{i|j}) / (2n).
SparseP input_affinities(const std::vector<float>& x, size_t n, size_t dim, double perplexity, int threads) {
  const size_t k = std::min(n - 1, static_cast<size_t>(3 * perplexity + 1));
  Neighbours nb = nearest_neighbours(x, n, dim, k, threads);
  std::vector<double> pc(n * k);  // [n, k] conditional p_{j|i}
  parallel_for(n, threads, [&](size_t lo, size_t hi) {
    for (size_t i = lo; i < hi; ++i) conditional_p(&nb.d2[i * k], k, perplexity, &pc[i * k]);
  });
  // Symmetrize: row i holds its own k entries and one for every j that has i as a neighbour;
  // sort each row by column and merge the pairs.
  SparseP P;
  P.row.assign(n + 1, 0);
  for (size_t e = 0; e < n * k; ++e) P.row[nb.index[e] + 1]++;
  for (size_t i = 0; i < n; ++i) P.row[i + 1] += P.row[i] + k;
  std::vector<std::pair<int, double>> entries(P.row[n]);
  std::vector<size_t> fill(P.row.begin(), P.row.end() - 1);
  for (size_t i = 0; i < n; ++i)
    for (size_t m = 0; m < k; ++m) {
      const int j = nb.index[i * k + m];
      const double v = pc[i * k + m];
      entries[fill[i]++] = {j, v};
      entries[fill[j]++] = {static_cast<int>(i), v};
    }
  size_t w = 0;
  for (size_t i = 0; i < n; ++i) {
    const size_t begin = w;
    std::sort(entries.begin() + P.row[i], entries.begin() + P.row[i + 1]);
    for (size_t e = P.row[i]; e < P.row[i + 1]; ++e) {
      if (w > begin && entries[w - 1].first == entries[e].first)
        entries[w - 1].second += entries[e].second;
      else
        entries[w++] = entries[e];
    }
    P.row[i] = begin;
  }
  P.row[n] = w;
  P.col.resize(w);
  P.val.resize(w);
  for (size_t e = 0; e < w; ++e) {
    P.col[e] = entries[e].first;
    P.val[e] = entries[e].second / (2.0 * n);
  }
  return P;
}

// ---- quadtree over the embedding ---------------------------------------------------------
// Rebuilt every iteration into the same buffers, top-down from the points sorted by their
// Morton (Z-order) code in the root square: every node owns a contiguous range of the sorted
// points, and nodes lie in memory in depth-first order.
//
// The repulsion is computed for groups of up to kGroup nearby points (the largest nodes with
// that few) with one walk each: a cell is taken whole when width^2 < theta^2 d^2 with d the
// distance from its centre of mass to the group's bounding box, so the Barnes-Hut criterion
// holds for every point of the group (each point's approximation is at least as fine as its
// own walk would give); leaves are single points (or duplicates), exact.
class QuadTree {
 public:
  static constexpr int kMaxDepth = 32;  // points in the same 2^-32 cell of the root share a leaf
  static constexpr int kGroup = 16;

  void build(const double* y, size_t n) {
    double minx = y[0], maxx = y[0], miny = y[1], maxy = y[1];
    for (size_t i = 1; i < n; ++i) {
      minx = std::min(minx, y[2 * i]);
      maxx = std::max(maxx, y[2 * i]);
      miny = std::min(miny, y[2 * i + 1]);
      maxy = std::max(maxy, y[2 * i + 1]);
    }
    const double side = std::max(maxx - minx, maxy - miny) * (1 + 1e-5) + 1e-5;
    auto cell = [side](double v, double lo) {
      return static_cast<uint64_t>(std::clamp((v - lo) / side * 4294967296.0, 0.0, 4294967295.0));
    };
    keys_.resize(n);
    for (size_t i = 0; i < n; ++i)
      keys_[i] = {interleave(cell(y[2 * i], minx)) | interleave(cell(y[2 * i + 1], miny)) << 1, static_cast<int>(i)};
    std::sort(keys_.begin(), keys_.end());
    px_.resize(n);
    py_.resize(n);
    for (size_t k = 0; k < n; ++k) {
      px_[k] = y[2 * keys_[k].second];
      py_[k] = y[2 * keys_[k].second + 1];
    }
    nodes_.clear();
    groups_.clear();
    nodes_.push_back(Node{0, 0, side * side, 0, static_cast<int>(n)});
    make(0, 0, false);
  }

  int groups() const { return static_cast<int>(groups_.size()); }

  // For the points of group g, over all other points j: sum of q_ij^2 Z^2 (yi - yj) into
  // f[2 i], f[2 i + 1] and of q_ij Z into sum_q[i], q_ij Z = 1 / (1 + |yi - yj|^2). `cells` is
  // scratch space.
  void repulsion(int g, double theta, std::vector<double>* cells, double* f, double* sum_q) const {
    const Node& gr = nodes_[groups_[g]];
    const int begin = gr.begin, count = gr.count;
    double gx0 = px_[begin], gx1 = gx0, gy0 = py_[begin], gy1 = gy0;
    for (int k = begin + 1; k < begin + count; ++k) {
      gx0 = std::min(gx0, px_[k]);
      gx1 = std::max(gx1, px_[k]);
      gy0 = std::min(gy0, py_[k]);
      gy1 = std::max(gy1, py_[k]);
    }
    const double theta2 = theta * theta;
    cells->clear();  // [m, 3]: centre of mass x, y and count of each cell taken whole
    int stack[3 * kMaxDepth + 8];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
      const Node& nd = nodes_[stack[--top]];
      const double dx = std::max({gx0 - nd.cx, nd.cx - gx1, 0.0}), dy = std::max({gy0 - nd.cy, nd.cy - gy1, 0.0});
      // A cell holding points of the group is opened whatever theta, down to their leaves.
      const bool holds_group = nd.begin < begin + count && begin < nd.begin + nd.count;
      if (nd.children == 0 || (!holds_group && nd.w2 < theta2 * (dx * dx + dy * dy))) {
        cells->insert(cells->end(), {nd.cx, nd.cy, double(nd.count)});
      } else {
        for (int c = nd.child + nd.children - 1; c >= nd.child; --c) stack[top++] = c;
        assert(top <= 3 * kMaxDepth + 8);
      }
    }
    double ax[kGroup] = {}, ay[kGroup] = {}, aq[kGroup] = {};
    const double* gx = &px_[begin];
    const double* gy = &py_[begin];
    for (size_t c = 0; c < cells->size(); c += 3) {
      const double cx = (*cells)[c], cy = (*cells)[c + 1], cnt = (*cells)[c + 2];
      for (int k = 0; k < count; ++k) {
        const double dx = gx[k] - cx, dy = gy[k] - cy;
        const double q = 1.0 / (1.0 + dx * dx + dy * dy), m = cnt * q * q;
        aq[k] += cnt * q;
        ax[k] += m * dx;
        ay[k] += m * dy;
      }
    }
    for (int k = 0; k < count; ++k) {
      const int i = keys_[begin + k].second;
      f[2 * i] = ax[k];
      f[2 * i + 1] = ay[k];
      sum_q[i] = aq[k] - 1.0;  // i's own leaf added 1 / (1 + 0) for i itself
    }
  }

 private:
  struct Node {
    double cx, cy;     // centre of mass (coordinate sums while building)
    double w2;         // squared cell width
    int begin, count;  // the sorted points [begin, begin + count)
    int child = -1;    // children (the non-empty quadrants) are nodes [child, child + children)
    int children = 0;  // 0: a leaf
  };
  static uint64_t interleave(uint64_t v) {  // bit b of v -> bit 2b
    v = (v | v << 16) & 0x0000ffff0000ffffull;
    v = (v | v << 8) & 0x00ff00ff00ff00ffull;
    v = (v | v << 4) & 0x0f0f0f0f0f0f0f0full;
    v = (v | v << 2) & 0x3333333333333333ull;
    return (v | v << 1) & 0x5555555555555555ull;
  }
  void make(int node, int depth, bool in_group) {
    const int begin = nodes_[node].begin, end = begin + nodes_[node].count;
    if (!in_group && end - begin <= kGroup) {
      groups_.push_back(node);
      in_group = true;
    }
    double sx = 0, sy = 0;
    if (end - begin == 1 || depth == kMaxDepth) {
      for (int k = begin; k < end; ++k) {
        sx += px_[k];
        sy += py_[k];
      }
    } else {
      // The points are sorted by code, so each quadrant (2 bits at this depth) is a sub-range.
      const int shift = 62 - 2 * depth;
      const int first = static_cast<int>(nodes_.size());
      for (int q = 0, lo = begin; q < 4 && lo < end; ++q) {
        const int hi = static_cast<int>(std::partition_point(keys_.begin() + lo, keys_.begin() + end,
                                                             [&](const std::pair<uint64_t, int>& key) {
                                                               return int(key.first >> shift & 3) <= q;
                                                             }) -
                                        keys_.begin());
        if (hi > lo) nodes_.push_back(Node{0, 0, nodes_[node].w2 / 4, lo, hi - lo});
        lo = hi;
      }
      const int last = static_cast<int>(nodes_.size());
      nodes_[node].child = first;
      nodes_[node].children = last - first;
      for (int c = first; c < last; ++c) {
        make(c, depth + 1, in_group);
        sx += nodes_[c].cx * nodes_[c].count;
        sy += nodes_[c].cy * nodes_[c].count;
      }
    }
    nodes_[node].cx = sx / (end - begin);
    nodes_[node].cy = sy / (end - begin);
  }
  std::vector<Node> nodes_;
  std::vector<int> groups_;                     // group roots, in depth-first order
  std::vector<std::pair<uint64_t, int>> keys_;  // (Morton code, point), sorted
  std::vector<double> px_, py_;                 // the points in that order
};

// Per-iteration buffers, allocated once.
struct GradientState {
  QuadTree tree;
  std::vector<double> attract, repulse;  // [n, 2]
  std::vector<double> sum_q, kl;         // [n]
};

// dC/dy_i = 4 (exag sum_j p_ij q_ij Z (yi - yj) - sum_j q_ij^2 Z^2 (yi - yj) / Z) into grad;
// with want_kl, returns KL(P || Q) with Q normalised by the Barnes-Hut estimate of Z.
double gradient(const SparseP& P, double exag, const std::vector<double>& y, size_t n, double theta, int threads,
                bool want_kl, GradientState* s, std::vector<double>* grad) {
  s->tree.build(y.data(), n);
  s->attract.resize(2 * n);
  s->repulse.resize(2 * n);
  s->sum_q.resize(n);
  s->kl.assign(n, 0.0);
  parallel_for(s->tree.groups(), threads, [&](size_t lo, size_t hi) {
    std::vector<double> cells;
    for (size_t g = lo; g < hi; ++g)
      s->tree.repulsion(static_cast<int>(g), theta, &cells, s->repulse.data(), s->sum_q.data());
  });
  parallel_for(n, threads, [&](size_t lo, size_t hi) {
    for (size_t i = lo; i < hi; ++i) {
      double ax = 0, ay = 0, kl = 0;
      for (size_t e = P.row[i]; e < P.row[i + 1]; ++e) {
        const int j = P.col[e];
        const double dx = y[2 * i] - y[2 * j], dy = y[2 * i + 1] - y[2 * j + 1];
        const double q = 1.0 / (1.0 + dx * dx + dy * dy), m = exag * P.val[e] * q;
        ax += m * dx;
        ay += m * dy;
        // + p_ij log Z below (sum p_ij = 1); a p_ij that underflowed to 0 adds nothing.
        if (want_kl && P.val[e] > 0) kl += P.val[e] * std::log(P.val[e] / q);
      }
      s->attract[2 * i] = ax;
      s->attract[2 * i + 1] = ay;
      s->kl[i] = kl;
    }
  });
  const double sum_q = std::accumulate(s->sum_q.begin(), s->sum_q.end(), 0.0);
  for (size_t k = 0; k < 2 * n; ++k) (*grad)[k] = 4.0 * (s->attract[k] - s->repulse[k] / sum_q);
  return want_kl ? std::accumulate(s->kl.begin(), s->kl.end(), 0.0) + std::log(sum_q) : 0.0;
}

}  // namespace

Neighbours nearest_neighbours(const std::vector<float>& x, size_t n, size_t dim, size_t k, int threads) {
  assert(k >= 1 && k < n && x.size() == n * dim);
  // Distances from a block of rows to all columns, the dim loop outside so the column loop
  // vectorises; float for the selection, the chosen neighbours' distances again in double.
  constexpr size_t kRows = 4;
  std::vector<float> xt(dim * n);  // [dim, n]
  for (size_t i = 0; i < n; ++i)
    for (size_t d = 0; d < dim; ++d) xt[d * n + i] = x[i * dim + d];
  Neighbours nb{k, std::vector<int>(n * k), std::vector<double>(n * k)};
  const size_t blocks = (n + kRows - 1) / kRows;
  parallel_for(blocks, threads, [&](size_t lo, size_t hi) {
    std::vector<float> dist(kRows * n);
    std::vector<int> cand(n);
    std::vector<std::pair<double, int>> best(k);
    for (size_t b = lo; b < hi; ++b) {
      const size_t i0 = b * kRows, rows = std::min(kRows, n - i0);
      std::fill(dist.begin(), dist.end(), 0.0f);
      for (size_t d = 0; d < dim; ++d) {
        const float* col = &xt[d * n];
        for (size_t r = 0; r < rows; ++r) {
          const float xi = x[(i0 + r) * dim + d];
          float* out = &dist[r * n];
          for (size_t j = 0; j < n; ++j) {
            const float t = col[j] - xi;
            out[j] += t * t;
          }
        }
      }
      for (size_t r = 0; r < rows; ++r) {
        const size_t i = i0 + r;
        const float* di = &dist[r * n];
        std::iota(cand.begin(), cand.end(), 0);
        std::swap(cand[i], cand.back());  // i itself is not a neighbour
        auto closer = [di](int a, int c) { return di[a] < di[c] || (di[a] == di[c] && a < c); };
        std::nth_element(cand.begin(), cand.begin() + (k - 1), cand.end() - 1, closer);
        for (size_t m = 0; m < k; ++m) {
          const int j = cand[m];
          double s = 0;
          for (size_t d = 0; d < dim; ++d) {
            const double t = double(x[i * dim + d]) - x[j * dim + d];
            s += t * t;
          }
          best[m] = {s, j};
        }
        std::sort(best.begin(), best.end());
        for (size_t m = 0; m < k; ++m) {
          nb.index[i * k + m] = best[m].second;
          nb.d2[i * k + m] = best[m].first;
        }
      }
    }
  });
  return nb;
}

Result<TsneResult> run_tsne(const std::vector<float>& x, size_t n, size_t dim, const TsneOptions& o) {
  auto t0 = std::chrono::steady_clock::now();
  if (n < 2 || dim == 0 || x.size() != n * dim) return invalid_argument("t-SNE needs an [n >= 2, dim >= 1] matrix");
  if (n > size_t(std::numeric_limits<int>::max())) return invalid_argument("t-SNE takes at most 2^31 - 1 points");
  if (!(o.perplexity > 0) || double(n - 1) < 3 * o.perplexity)
    return invalid_argument("perplexity " + std::to_string(o.perplexity) + " needs more than " +
                            std::to_string(static_cast<size_t>(3 * o.perplexity)) + " points, got " +
                            std::to_string(n));
  if (!(o.theta >= 0)) return invalid_argument("theta must be >= 0");
  if (o.iterations < 1 || o.exaggeration_iterations < 0) return invalid_argument("iterations must be >= 1");
  for (float v : x)
    if (!std::isfinite(v)) return invalid_argument("t-SNE input holds NaN or Inf");
  int threads = o.threads > 0 ? o.threads : std::max(1u, std::thread::hardware_concurrency());

  SparseP P = input_affinities(x, n, dim, o.perplexity, threads);
  TsneResult r;
  r.affinity_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::mt19937_64 rng(o.seed);
  std::normal_distribution<double> g(0.0, 1e-4);
  r.y.resize(2 * n);
  for (auto& v : r.y) v = g(rng);
  const double eta = o.learning_rate > 0 ? o.learning_rate : std::max(double(n) / o.exaggeration / 4.0, 50.0);
  GradientState state;
  std::vector<double> grad(2 * n), upd(2 * n), gains(2 * n);
  for (int it = 0; it < o.iterations; ++it) {
    bool early = it < o.exaggeration_iterations;
    // Each phase starts with zero updates and unit gains: scikit-learn runs its gradient
    // descent twice, each time from fresh state.
    if (it == 0 || it == o.exaggeration_iterations) {
      std::fill(upd.begin(), upd.end(), 0.0);
      std::fill(gains.begin(), gains.end(), 1.0);
    }
    double exag = early ? o.exaggeration : 1.0;
    double momentum = early ? 0.5 : 0.8;
    gradient(P, exag, r.y, n, o.theta, threads, false, &state, &grad);
    for (size_t k = 0; k < 2 * n; ++k) {
      // The gain grows while the steps keep their direction (update and gradient of opposite
      // sign), else shrinks; a zero update (first step of a phase) counts as a change.
      gains[k] = upd[k] * grad[k] < 0 ? gains[k] + 0.2 : std::max(gains[k] * 0.8, 0.01);
      upd[k] = momentum * upd[k] - eta * gains[k] * grad[k];
      r.y[k] += upd[k];
    }
    double mx = 0, my = 0;
    for (size_t i = 0; i < n; ++i) {
      mx += r.y[2 * i];
      my += r.y[2 * i + 1];
    }
    mx /= n;
    my /= n;
    for (size_t i = 0; i < n; ++i) {
      r.y[2 * i] -= mx;
      r.y[2 * i + 1] -= my;
    }
  }
  r.kl = gradient(P, 1.0, r.y, n, o.theta, threads, true, &state, &grad);
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

std::vector<double> kl_gradient(const std::vector<float>& x, size_t n, size_t dim, const std::vector<double>& y,
                                double perplexity, double theta, int threads) {
  GradientState state;
  std::vector<double> grad(2 * n);
  gradient(input_affinities(x, n, dim, perplexity, threads), 1.0, y, n, theta, threads, false, &state, &grad);
  return grad;
}

double exact_kl(const std::vector<float>& x, size_t n, size_t dim, const std::vector<double>& y, double perplexity) {
  SparseP P = input_affinities(x, n, dim, perplexity, 1);
  double sum_q = 0;
  for (size_t i = 0; i < n; ++i)
    for (size_t j = 0; j < n; ++j)
      if (i != j) {
        double dx = y[2 * i] - y[2 * j], dy = y[2 * i + 1] - y[2 * j + 1];
        sum_q += 1.0 / (1.0 + dx * dx + dy * dy);
      }
  double kl = 0;
  for (size_t i = 0; i < n; ++i)
    for (size_t e = P.row[i]; e < P.row[i + 1]; ++e) {
      int j = P.col[e];
      double dx = y[2 * i] - y[2 * j], dy = y[2 * i + 1] - y[2 * j + 1];
      double q = 1.0 / (1.0 + dx * dx + dy * dy) / sum_q;
      if (P.val[e] > 0) kl += P.val[e] * std::log(P.val[e] / q);
    }
  return kl;
}

}  // namespace rold::tsne
