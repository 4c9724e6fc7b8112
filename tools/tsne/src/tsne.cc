// Barnes-Hut t-SNE: exhaustive kNN -> sparse P; quadtree repulsion; gradient descent with
// momentum and gains on scikit-learn's schedule.
#include "rold/tsne/tsne.h"

#include <algorithm>
#include <atomic>
#include <cassert>
#include <chrono>
#include <cmath>
#include <numeric>
#include <random>
#include <thread>

namespace rold::tsne {
namespace {

// f(lo, hi) over [0, n) in chunks of `grain` taken by `threads` threads in turn. Each index is
// computed by one call whatever the thread count, so per-index results do not depend on it.
template <class F>
void parallel_for(size_t n, int threads, F&& f) {
  constexpr size_t grain = 128;
  if (threads <= 1 || n <= grain) {
    f(size_t(0), n);
    return;
  }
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

// P as scikit-learn and bhtsne define it: k = min(n - 1, floor(3 perplexity + 1)) neighbours,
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
class QuadTree {
 public:
  QuadTree(const double* y, size_t n) : y_(y) {
    double minx = 1e300, miny = 1e300, maxx = -1e300, maxy = -1e300;
    for (size_t i = 0; i < n; ++i) {
      minx = std::min(minx, y[2 * i]);
      maxx = std::max(maxx, y[2 * i]);
      miny = std::min(miny, y[2 * i + 1]);
      maxy = std::max(maxy, y[2 * i + 1]);
    }
    double hw = std::max(maxx - minx, maxy - miny) / 2 * (1 + 1e-5) + 1e-5;
    nodes_.reserve(2 * n + 16);
    nodes_.push_back(Node{(minx + maxx) / 2, (miny + maxy) / 2, hw});
    for (size_t i = 0; i < n; ++i) insert(0, static_cast<int>(i), 0);
  }
  // Sum over all other points of q^2 (yi - yj) (into f) and of q (returned), q = 1/(1+d^2),
  // with cells taken whole when width / distance < theta.
  double repulsion(size_t i, double theta, double* fx, double* fy) const {
    const double xi = y_[2 * i], yi = y_[2 * i + 1];
    double sum_q = 0;
    int stack[256];
    int top = 0;
    stack[top++] = 0;
    const double theta2 = theta * theta;
    while (top > 0) {
      const Node& nd = nodes_[stack[--top]];
      if (nd.count == 0) continue;
      double dx = xi - nd.cx, dy = yi - nd.cy;
      double d2 = dx * dx + dy * dy;
      bool leaf = nd.child < 0;
      if (leaf && nd.point == static_cast<int>(i) && nd.count == 1) continue;
      double width = 2 * nd.hw;
      if (leaf || width * width < theta2 * d2) {
        double cnt = nd.count;
        if (leaf && nd.point == static_cast<int>(i)) cnt -= 1;  // duplicates of i, not i
        double q = 1.0 / (1.0 + d2);
        sum_q += cnt * q;
        double m = cnt * q * q;
        *fx += m * dx;
        *fy += m * dy;
      } else {
        for (int c = 0; c < 4; ++c)
          if (top < 255) stack[top++] = nd.child + c;
      }
    }
    return sum_q;
  }

 private:
  struct Node {
    double x0, y0, hw;      // centre and half width of the cell
    double cx = 0, cy = 0;  // centre of mass
    int count = 0;
    int child = -1;  // first of 4 children, or -1 for a leaf
    int point = -1;  // a leaf's point (duplicates add to count)
  };
  void insert(int node, int p, int depth) {
    const double px = y_[2 * p], py = y_[2 * p + 1];
    for (;;) {
      Node& nd = nodes_[node];
      nd.cx = (nd.cx * nd.count + px) / (nd.count + 1);
      nd.cy = (nd.cy * nd.count + py) / (nd.count + 1);
      nd.count++;
      if (nd.child < 0) {
        if (nd.count == 1) {
          nd.point = p;
          return;
        }
        const double qx = y_[2 * nd.point], qy = y_[2 * nd.point + 1];
        if ((qx == px && qy == py) || depth > 60) return;  // duplicate: one leaf, count > 1
        // Split: move the resident point down, then continue with p.
        int resident = nd.point;
        int resident_count = nd.count - 1;
        split(node);
        Node& n2 = nodes_[node];
        int c = n2.child + quadrant(n2, qx, qy);
        nodes_[c].point = resident;
        nodes_[c].count = resident_count;
        nodes_[c].cx = qx;
        nodes_[c].cy = qy;
        nodes_[node].point = -1;
      }
      Node& n3 = nodes_[node];
      node = n3.child + quadrant(n3, px, py);
      ++depth;
    }
  }
  static int quadrant(const Node& nd, double x, double y) { return (x >= nd.x0 ? 1 : 0) + (y >= nd.y0 ? 2 : 0); }
  void split(int node) {
    double x0 = nodes_[node].x0, y0 = nodes_[node].y0, h = nodes_[node].hw / 2;
    int first = static_cast<int>(nodes_.size());
    nodes_.push_back(Node{x0 - h, y0 - h, h});
    nodes_.push_back(Node{x0 + h, y0 - h, h});
    nodes_.push_back(Node{x0 - h, y0 + h, h});
    nodes_.push_back(Node{x0 + h, y0 + h, h});
    nodes_[node].child = first;
  }
  const double* y_;
  std::vector<Node> nodes_;
};

// dC/dy = 4 (exag * sum_j p_ij q_ij Z (yi - yj) - sum_j q_ij^2 Z^2 (yi - yj) / Z) and, when
// kl != nullptr, KL(P || Q) with Q normalised by the Barnes-Hut estimate of Z.
void gradient(const SparseP& P, double exag, const std::vector<double>& y, size_t n, double theta, int threads,
              std::vector<double>* grad, double* kl) {
  QuadTree tree(y.data(), n);
  std::vector<double> neg(2 * n, 0.0), sumq_part(n, 0.0);
  parallel_for(n, threads, [&](size_t lo, size_t hi) {
    for (size_t i = lo; i < hi; ++i) sumq_part[i] = tree.repulsion(i, theta, &neg[2 * i], &neg[2 * i + 1]);
  });
  double sum_q = std::accumulate(sumq_part.begin(), sumq_part.end(), 0.0);
  double klsum = 0;
  for (size_t i = 0; i < n; ++i) {
    double ax = 0, ay = 0;
    for (size_t e = P.row[i]; e < P.row[i + 1]; ++e) {
      int j = P.col[e];
      double dx = y[2 * i] - y[2 * j], dy = y[2 * i + 1] - y[2 * j + 1];
      double q = 1.0 / (1.0 + dx * dx + dy * dy);
      double m = exag * P.val[e] * q;
      ax += m * dx;
      ay += m * dy;
      if (kl) klsum += P.val[e] * std::log(std::max(P.val[e], 1e-300) / std::max(q / sum_q, 1e-300));
    }
    (*grad)[2 * i] = 4.0 * (ax - neg[2 * i] / sum_q);
    (*grad)[2 * i + 1] = 4.0 * (ay - neg[2 * i + 1] / sum_q);
  }
  if (kl) *kl = klsum;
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
  if (!(o.perplexity > 0) || double(n - 1) < 3 * o.perplexity)
    return invalid_argument("perplexity " + std::to_string(o.perplexity) + " needs more than " +
                            std::to_string(static_cast<size_t>(3 * o.perplexity)) + " points, got " +
                            std::to_string(n));
  if (!(o.theta > 0)) return invalid_argument("theta must be > 0");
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
    gradient(P, exag, r.y, n, o.theta, threads, &grad, nullptr);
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
  gradient(P, 1.0, r.y, n, o.theta, threads, &grad, &r.kl);
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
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
      kl += P.val[e] * std::log(P.val[e] / q);
    }
  return kl;
}

}  // namespace rold::tsne
