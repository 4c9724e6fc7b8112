#include "rold/trainer/encoder_probe.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include <Eigen/Cholesky>

#include "rold/shards/reader.h"
#include "rold/trainer/tensor.h"

namespace rold::trainer {
namespace {

struct Split {
  std::vector<int64_t> rows;
};

template <class D>
Split rows_of(const D& d, const std::vector<int64_t>& episodes) {
  Split s;
  std::vector<int64_t> sorted = episodes;
  std::sort(sorted.begin(), sorted.end());
  for (int64_t i = 0; i < static_cast<int64_t>(d.episode.size()); ++i)
    if (std::binary_search(sorted.begin(), sorted.end(), d.episode[i])) s.rows.push_back(i);
  return s;
}

// Standardized features with a trailing 1 (the intercept, not regularized).
struct Scaler {
  Eigen::RowVectorXd mean, inv_std;
  Eigen::MatrixXd apply(const Eigen::MatrixXd& x, const std::vector<int64_t>& rows) const {
    Eigen::MatrixXd out(rows.size(), x.cols() + 1);
    for (size_t i = 0; i < rows.size(); ++i) {
      out.row(i).head(x.cols()) = (x.row(rows[i]) - mean).cwiseProduct(inv_std);
      out(i, x.cols()) = 1.0;
    }
    return out;
  }
};

Scaler fit_scaler(const Eigen::MatrixXd& x, const std::vector<int64_t>& rows) {
  Scaler s;
  s.mean = Eigen::RowVectorXd::Zero(x.cols());
  Eigen::RowVectorXd sq = Eigen::RowVectorXd::Zero(x.cols());
  for (int64_t r : rows) s.mean += x.row(r);
  s.mean /= double(rows.size());
  for (int64_t r : rows) sq += (x.row(r) - s.mean).cwiseAbs2();
  s.inv_std.resize(x.cols());
  for (int j = 0; j < x.cols(); ++j) {
    const double sd = std::sqrt(sq(j) / double(rows.size()));
    s.inv_std(j) = sd > 1e-12 ? 1.0 / sd : 0.0;  // a constant feature carries nothing
  }
  return s;
}

Eigen::MatrixXd gather(const Eigen::MatrixXd& y, const std::vector<int64_t>& rows) {
  Eigen::MatrixXd out(rows.size(), y.cols());
  for (size_t i = 0; i < rows.size(); ++i) out.row(i) = y.row(rows[i]);
  return out;
}

Eigen::MatrixXd fit(const Eigen::MatrixXd& a, const Eigen::MatrixXd& y, double lambda) {
  Eigen::MatrixXd g = a.transpose() * a;
  const int f = static_cast<int>(a.cols()) - 1;
  for (int j = 0; j < f; ++j) g(j, j) += lambda * double(a.rows());
  return g.ldlt().solve(a.transpose() * y);
}

std::vector<double> r2_of(const Eigen::MatrixXd& pred, const Eigen::MatrixXd& y) {
  std::vector<double> r(y.cols());
  for (int j = 0; j < y.cols(); ++j) {
    const double mean = y.col(j).mean();
    const double sst = (y.col(j).array() - mean).square().sum();
    const double sse = (y.col(j) - pred.col(j)).squaredNorm();
    r[j] = sst > 0 ? 1.0 - sse / sst : 0.0;
  }
  return r;
}

double mean_of(const std::vector<double>& v) {
  return v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / double(v.size());
}

}  // namespace

Result<ProbeResult> ridge_probe(const ProbeData& data, const ProbeOptions& o) {
  if (data.rows == 0 || data.x.size() != size_t(data.rows * data.features) ||
      data.y.size() != size_t(data.rows * data.targets) || data.episode.size() != size_t(data.rows))
    return invalid_argument("probe: features, targets and episodes differ in rows (or are empty)");
  struct {
    Eigen::MatrixXd x, y;
    const std::vector<int64_t>& episode;
  } d{Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
          data.x.data(), data.rows, data.features),
      Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
          data.y.data(), data.rows, data.targets),
      data.episode};
  if (!(o.holdout > 0 && o.holdout < 1) || !(o.validation > 0 && o.validation < 1))
    return invalid_argument("probe: --holdout and the validation share must be in (0, 1)");
  std::vector<int64_t> eps = d.episode;
  std::sort(eps.begin(), eps.end());
  eps.erase(std::unique(eps.begin(), eps.end()), eps.end());
  if (eps.size() < 3) return invalid_argument("probe: needs at least 3 episodes, got " + std::to_string(eps.size()));
  Rng rng(o.seed);
  for (size_t i = eps.size() - 1; i > 0; --i) std::swap(eps[i], eps[rng.next_u64() % (i + 1)]);  // Fisher-Yates
  const size_t n_test = std::clamp<size_t>(size_t(std::ceil(o.holdout * double(eps.size()))), 1, eps.size() - 2);
  const std::vector<int64_t> test(eps.begin(), eps.begin() + n_test), train(eps.begin() + n_test, eps.end());
  const size_t n_val = std::clamp<size_t>(size_t(std::ceil(o.validation * double(train.size()))), 1, train.size() - 1);
  const std::vector<int64_t> val(train.begin(), train.begin() + n_val), fit_eps(train.begin() + n_val, train.end());

  ProbeResult r;
  {
    const Split fr = rows_of(d, fit_eps), vr = rows_of(d, val);
    const Scaler sc = fit_scaler(d.x, fr.rows);
    const Eigen::MatrixXd a = sc.apply(d.x, fr.rows), av = sc.apply(d.x, vr.rows);
    const Eigen::MatrixXd y = gather(d.y, fr.rows), yv = gather(d.y, vr.rows);
    r.validation_r2 = -std::numeric_limits<double>::infinity();
    for (double lambda : o.lambdas) {
      const double score = mean_of(r2_of(av * fit(a, y, lambda), yv));
      if (score > r.validation_r2) {
        r.validation_r2 = score;
        r.lambda = lambda;
      }
    }
  }
  const Split tr = rows_of(d, train), te = rows_of(d, test);
  const Scaler sc = fit_scaler(d.x, tr.rows);
  const Eigen::MatrixXd w = fit(sc.apply(d.x, tr.rows), gather(d.y, tr.rows), r.lambda);
  r.r2 = r2_of(sc.apply(d.x, te.rows) * w, gather(d.y, te.rows));
  r.train_episodes = static_cast<int64_t>(train.size());
  r.test_episodes = static_cast<int64_t>(test.size());
  r.train_frames = static_cast<int64_t>(tr.rows.size());
  r.test_frames = static_cast<int64_t>(te.rows.size());
  return r;
}

Result<ProbeTarget> parse_probe_target(const std::string& text) {
  ProbeTarget t;
  const size_t a = text.find(':');
  t.key = text.substr(0, a);
  if (t.key.empty()) return invalid_argument("--target '" + text + "' names no key");
  if (a == std::string::npos) return t;
  const size_t b = text.find(':', a + 1);
  if (b == std::string::npos) return invalid_argument("--target '" + text + "': expected KEY:FROM:TO");
  try {
    size_t used = 0;
    t.from = std::stoi(text.substr(a + 1, b - a - 1), &used);
    if (used != b - a - 1) throw std::invalid_argument("from");
    t.to = std::stoi(text.substr(b + 1), &used);
    if (used != text.size() - b - 1) throw std::invalid_argument("to");
  } catch (const std::exception&) {
    return invalid_argument("--target '" + text + "': FROM and TO must be integers");
  }
  if (t.from < 0 || t.to <= t.from) return invalid_argument("--target '" + text + "': needs 0 <= FROM < TO");
  return t;
}

Result<ProbeData> load_probe_data(const std::string& shards_root, const std::string& subset, const std::string& view,
                                  const std::vector<ProbeTarget>& targets) {
  ROLD_ASSIGN_OR_RETURN(std::shared_ptr<shards::ShardSet> set, shards::ShardSet::open(shards_root));
  const std::string manifest = set->path_of(shards::kManifestName);
  auto it = set->manifest().subsets.find(subset);
  if (it == set->manifest().subsets.end())
    return not_found("subset '" + subset + "' is not in the shard set").at_file(manifest);
  if (it->second.episodes == 0) return data_error("subset '" + subset + "' has no episodes").at_file(manifest);
  if (targets.empty()) return invalid_argument("probe: no --target");
  for (const auto& t : targets)
    if (t.key != "state")
      return invalid_argument("--target key '" + t.key +
                              "': the manifest records no per-key state offsets; name dims of the stored state "
                              "vector as state:FROM:TO (the registry's state keys concatenated in order)");
  std::vector<std::vector<float>> rows_x, rows_y;
  ProbeData d;
  shards::Episode e;
  std::vector<std::string> views;
  int feature_dim = -1;
  for (uint64_t k = 0; k < it->second.episodes; ++k) {
    ROLD_RETURN_IF_ERROR(set->read_episode(subset, k, &e));
    if (k == 0) {
      for (const auto& v : e.views)
        if ((view == "all" || v.name == view) && v.feature_dim > 0) views.push_back(v.name);
      std::sort(views.begin(), views.end());
      if (views.empty())
        return data_error("subset '" + subset + "' has no stored feature for view '" + view + "'").at_file(manifest);
      for (const auto& t : targets) {
        const int to = t.to < 0 ? e.state_dim : t.to;
        if (e.state_dim == 0 || to > e.state_dim)
          return data_error("--target state:" + std::to_string(t.from) + ":" + std::to_string(to) +
                            " is outside the stored state of " + std::to_string(e.state_dim) + " values")
              .at_file(manifest)
              .at_key(std::string(shards::keys::kState));
        for (int j = t.from; j < to; ++j) d.target_names.push_back("state[" + std::to_string(j) + "]");
      }
    }
    std::vector<const shards::EpisodeView*> vs;
    int f = 0;
    for (const auto& name : views) {
      auto vit = std::find_if(e.views.begin(), e.views.end(), [&](const auto& v) { return v.name == name; });
      if (vit == e.views.end() || vit->feature_dim == 0)
        return data_error("episode " + std::to_string(k) + " lacks view '" + name + "'")
            .at_file(manifest)
            .at_key(shards::keys::view_feature(name));
      vs.push_back(&*vit);
      f += vit->feature_dim;
    }
    if (feature_dim < 0) feature_dim = f;
    if (f != feature_dim) return data_error("feature size changes between episodes").at_file(manifest);
    for (int64_t t = 0; t < e.num_steps; ++t) {
      std::vector<float> x;
      x.reserve(f);
      for (const auto* v : vs)
        for (int j = 0; j < v->feature_dim; ++j)
          x.push_back(shards::half_to_float(v->feature[size_t(t) * v->feature_dim + j]));
      std::vector<float> y;
      for (const auto& tg : targets) {
        const int to = tg.to < 0 ? e.state_dim : tg.to;
        for (int j = tg.from; j < to; ++j) y.push_back(e.state[size_t(t) * e.state_dim + j]);
      }
      rows_x.push_back(std::move(x));
      rows_y.push_back(std::move(y));
      d.episode.push_back(static_cast<int64_t>(k));
    }
  }
  d.rows = static_cast<int64_t>(rows_x.size());
  d.features = feature_dim;
  d.targets = static_cast<int64_t>(d.target_names.size());
  d.x.reserve(size_t(d.rows * d.features));
  d.y.reserve(size_t(d.rows * d.targets));
  for (size_t i = 0; i < rows_x.size(); ++i) {
    d.x.insert(d.x.end(), rows_x[i].begin(), rows_x[i].end());
    d.y.insert(d.y.end(), rows_y[i].begin(), rows_y[i].end());
  }
  return d;
}

}  // namespace rold::trainer
