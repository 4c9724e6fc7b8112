#include "rold/bench/ingest.h"

#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <string_view>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "timing.h"
#include "rold/normalize/encoder.h"
#include "rold/normalize/image.h"
#include "rold/shards/example.h"
#include "rold/shards/file_io.h"
#include "rold/sim/tfds_writer.h"

namespace rold::bench {
namespace {

namespace fs = std::filesystem;

// A pool of distinct 256x320 camera-like JPEGs (smooth gradients, shapes and noise, so
// that they compress like real frames), cycled to reach the target size.
std::vector<std::string> jpeg_pool(int n, int h, int w) {
  std::vector<std::string> pool;
  cv::RNG rng(1234);
  for (int i = 0; i < n; ++i) {
    cv::Mat img(h, w, CV_8UC3);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        img.at<cv::Vec3b>(y, x) =
            cv::Vec3b(static_cast<uint8_t>((x + i * 3) % 256), static_cast<uint8_t>((y * 2 + i) % 256),
                      static_cast<uint8_t>((x + y + 5 * i) % 256));
    for (int k = 0; k < 6; ++k)
      cv::circle(img, cv::Point(rng.uniform(0, w), rng.uniform(0, h)), rng.uniform(8, 50),
                 cv::Scalar(rng.uniform(0, 255), rng.uniform(0, 255), rng.uniform(0, 255)), -1);
    cv::Mat noise(h, w, CV_8UC3);
    cv::randn(noise, cv::Scalar::all(0), cv::Scalar::all(12));
    img += noise;
    std::vector<uint8_t> buf;
    cv::imencode(".jpg", img, buf, {cv::IMWRITE_JPEG_QUALITY, 90});
    pool.emplace_back(buf.begin(), buf.end());
  }
  return pool;
}

struct ChildUsage {
  long peak_rss_kib = 0;
  double cpu_seconds = 0;  // user + system
};

ChildUsage run_child(const std::vector<std::string>& args, int* status) {
  pid_t pid = ::fork();
  if (pid == 0) {
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv("/proc/self/exe", argv.data());
    ::_exit(127);
  }
  struct rusage ru {};
  ::wait4(pid, status, 0, &ru);
  ChildUsage u;
  u.peak_rss_kib = ru.ru_maxrss;
  u.cpu_seconds = ru.ru_utime.tv_sec + ru.ru_utime.tv_usec * 1e-6 + ru.ru_stime.tv_sec + ru.ru_stime.tv_usec * 1e-6;
  return u;
}

// The bench's input in the real TFDS layout: episodes of T steps, 2 views cycling through
// the pool, until `target` bytes.
Status write_input(const std::string& ds_dir, const std::vector<std::string>& pool, int H, int W, int T,
                   uint64_t target) {
  using L = sim::TfdsLeaf;
  std::vector<L> leaves = {
      {"steps/action", L::Type::kTensor, "float32", {7}, "none", "[3x delta pos, 3x delta euler, 1x gripper]"},
      {"steps/observation/image", L::Type::kImage, "uint8", {H, W, 3}, "jpeg", ""},
      {"steps/observation/wrist_image", L::Type::kImage, "uint8", {H, W, 3}, "jpeg", ""},
      {"steps/observation/state", L::Type::kTensor, "float32", {8}, "none", ""},
      {"steps/language_instruction", L::Type::kText, "string", {}, "", ""},
      {"steps/is_first", L::Type::kScalar, "bool", {}, "none", ""},
      {"steps/is_last", L::Type::kScalar, "bool", {}, "none", ""},
      {"steps/is_terminal", L::Type::kScalar, "bool", {}, "none", ""},
      {"steps/reward", L::Type::kScalar, "float32", {}, "none", ""},
      {"episode_metadata/file_path", L::Type::kText, "string", {}, "", ""},
  };
  sim::TfdsWriterOptions wo;
  wo.target_shard_bytes = 256ull << 20;
  ROLD_ASSIGN_OR_RETURN(auto w, sim::TfdsWriter::create(ds_dir, "bench_oxe", "0.1.0", leaves, wo));
  uint64_t written = 0;
  std::string ex;
  for (int e = 0; written < target; ++e) {
    std::vector<float> action, state, reward;
    std::vector<int64_t> first, last;
    std::vector<std::string_view> im, wr;
    std::vector<std::string> text(static_cast<size_t>(T), "pick up the object " + std::to_string(e % 7));
    std::vector<std::string> path = {"episode_" + std::to_string(e)};
    for (int t = 0; t < T; ++t) {
      for (int d = 0; d < 6; ++d) action.push_back(0.01f * std::sin(0.1f * t + d + e));
      action.push_back(t > T / 2 ? 1.f : 0.f);
      for (int d = 0; d < 8; ++d) state.push_back(0.1f * d + 0.001f * t);
      reward.push_back(t == T - 1);
      first.push_back(t == 0);
      last.push_back(t == T - 1);
      im.push_back(pool[(e * 7 + t) % pool.size()]);
      wr.push_back(pool[(e * 11 + t + 3) % pool.size()]);
    }
    shards::ExampleBuilder b;
    b.add_floats("steps/action", action);
    b.add_bytes("steps/observation/image", im);
    b.add_bytes("steps/observation/wrist_image", wr);
    b.add_floats("steps/observation/state", state);
    b.add_bytes("steps/language_instruction", text);
    b.add_int64s("steps/is_first", first);
    b.add_int64s("steps/is_last", last);
    b.add_int64s("steps/is_terminal", last);
    b.add_floats("steps/reward", reward);
    b.add_bytes("episode_metadata/file_path", path);
    b.serialize(&ex);
    ROLD_RETURN_IF_ERROR(w->write_episode("train", ex));
    written += ex.size() + 16;
  }
  return w->finish();
}

}  // namespace

Status run_ingest_bench(const IngestBenchOptions& f) {
  std::string base = f.dir.empty()
                         ? (fs::temp_directory_path() / ("rold-bench-ingest-" + std::to_string(::getpid()))).string()
                         : f.dir;
  std::error_code ec;
  fs::create_directories(base, ec);
  const std::string input = base + "/input", output = base + "/output", registry = base + "/bench.yaml";
  fs::remove_all(output, ec);
  const int H = 256, W = 320, T = f.steps;
  constexpr int kImageSize = 224, kJpegQuality = 90;  // the registry's defaults below
  auto pool = jpeg_pool(64, H, W);
  uint64_t pool_bytes = 0;
  for (const auto& p : pool) pool_bytes += p.size();
  std::printf("rold bench ingest: %llu MiB of OXE-like input (2 views %dx%d JPEG, %d-step episodes) in %s\n",
              static_cast<unsigned long long>(f.size_mib), H, W, T, base.c_str());
  std::printf("  mean JPEG size: %.1f KB\n", pool_bytes / 1e3 / pool.size());

  // The JPEG-decode bound: the pool decoded on one core with cv::imdecode (what OpenCV-,
  // TF- or PIL-based pipelines call: libjpeg-turbo to pixels) into one reused image (a fresh
  // one per call makes the figure depend on malloc's state: 0.37-0.43 ms here), before and
  // after the ingest, since the machine's speed drifts; the ratios use the faster of the two
  // (the conservative choice). CPU time per image does not depend on what else runs. The
  // plain libjpeg-turbo decode to BGR (no OpenCV copy) is printed beside it.
  cv::setNumThreads(1);
  auto decode_cpu = [&](bool opencv) {
    auto t0 = Clock::now();
    std::clock_t c0 = std::clock();
    int n = 0;
    cv::Mat image;
    while (seconds_since(t0) < 2.0)
      for (const auto& p : pool) {
        if (opencv) {
          cv::Mat buf(1, static_cast<int>(p.size()), CV_8UC1, const_cast<char*>(p.data()));
          cv::imdecode(buf, cv::IMREAD_COLOR, &image);
          n += !image.empty();
        } else {
          n += normalize::decode_image(p, "jpeg").ok();
        }
      }
    return 1e3 * static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC / std::max(n, 1);
  };
  const double before_ms = decode_cpu(true), plain_ms = decode_cpu(false);
  unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  int workers = f.workers > 0 ? f.workers : static_cast<int>(cores);
  const int bound_cores = std::min<int>(static_cast<int>(cores), workers);
  std::printf("  JPEG decode before: cv::imdecode %.3f ms CPU per image, libjpeg-turbo to BGR %.3f ms\n", before_ms,
              plain_ms);
  {  // Where an image's CPU goes on the ingest's path (one core, medians of 9 rounds over the pool).
    auto image_encoder = normalize::make_builtin_image_encoder();
    normalize::YCbCr420 planes;
    std::vector<float> feature(static_cast<size_t>(image_encoder->dim()));
    std::vector<double> t_planes, t_jpeg, t_feature;
    for (int round = 0; round < 9; ++round) {
      double a = 0, b = 0, c = 0;
      for (const auto& p : pool) {
        std::clock_t c0 = std::clock();
        if (!normalize::crop_resize_jpeg(p, H, W, kImageSize, &planes))
          return internal_error("the bench's JPEGs do not take the plane path");
        std::clock_t c1 = std::clock();
        auto jpg = normalize::encode_jpeg(planes, kJpegQuality);
        std::clock_t c2 = std::clock();
        Status st = image_encoder->encode_planes(planes, feature.data());
        std::clock_t c3 = std::clock();
        if (!jpg.ok() || !st.ok()) return internal_error("the image path failed");
        a += c1 - c0, b += c2 - c1, c += c3 - c2;
      }
      const double per = 1e3 / CLOCKS_PER_SEC / static_cast<double>(pool.size());
      t_planes.push_back(a * per), t_jpeg.push_back(b * per), t_feature.push_back(c * per);
    }
    const double mp = median(t_planes), mj = median(t_jpeg), mf = median(t_feature);
    std::printf(
        "  image path per image: crop+resize from the coefficients %.3f ms, re-encode %.3f ms, built-in "
        "features %.3f ms; sum %.3f ms\n",
        mp, mj, mf, mp + mj + mf);
  }

  // The input, in the real TFDS layout (generated once; reused when present).
  std::string ds_dir = input + "/bench_oxe/0.1.0";
  if (!fs::exists(ds_dir + "/dataset_info.json")) {
    ROLD_RETURN_IF_ERROR(write_input(ds_dir, pool, H, W, T, f.size_mib << 20));
  }
  std::ofstream(registry) << "version: 1\n"
                             "defaults: {image_size: "
                          << kImageSize << ", jpeg_quality: " << kJpegQuality
                          << ", checks: {min_steps: 16}}\n"
                             "subsets:\n"
                             "  bench_oxe:\n"
                             "    embodiment: bench_arm\n"
                             "    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}\n"
                             "    gripper: {kind: binary, close_is_positive: true, range: [0, 1]}\n"
                             "    views: {image: observation/image, wrist: observation/wrist_image}\n"
                             "    instruction: language_instruction\n"
                             "    state: [observation/state]\n";
  uint64_t in_bytes = 0;
  for (const auto& e : fs::directory_iterator(ds_dir)) in_bytes += e.is_regular_file() ? e.file_size() : 0;

  // The ingest itself, in a child process so that its peak RSS is its own.
  auto t0 = Clock::now();
  int status = 0;
  ChildUsage usage = run_child({"rold", "ingest", "--registry", registry, "--input", input, "--output", output,
                                "--workers", std::to_string(workers), "--quiet"},
                               &status);
  long rss_kib = usage.peak_rss_kib;
  double secs = seconds_since(t0);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
    return internal_error("the ingest child failed with status " + std::to_string(status));
  auto rep = shards::read_file(output + "/report.json");
  if (!rep.ok()) return rep.status();
  auto j = nlohmann::json::parse(*rep);
  uint64_t eps = j["totals"]["episodes_this_run"].get<uint64_t>();
  uint64_t out_bytes = 0;
  for (const auto& e : fs::recursive_directory_iterator(output)) out_bytes += e.is_regular_file() ? e.file_size() : 0;
  const double after_ms = decode_cpu(true), decode_cpu_ms = std::min(before_ms, after_ms);
  const double bound_eps = bound_cores * 1e3 / decode_cpu_ms / (2.0 * T);
  std::printf(
      "  JPEG decode after: cv::imdecode %.3f ms -> bound %.2f episodes/s on %d core(s) (the faster, %.3f ms)\n",
      after_ms, bound_eps, bound_cores, decode_cpu_ms);
  double eps_s = eps / secs;
  std::printf("  episodes: %llu, input %.1f MB, output %.1f MB (%.2fx of input)\n",
              static_cast<unsigned long long>(eps), in_bytes / 1e6, out_bytes / 1e6,
              static_cast<double>(out_bytes) / std::max<uint64_t>(in_bytes, 1));
  std::printf(
      "  ingest: %.1f s, %.2f episodes/s, %.1f MB/s, %.1f%% of the decode bound, peak RSS %.0f MiB (workers %d)\n",
      secs, eps_s, in_bytes / secs / 1e6, 100.0 * eps_s / std::max(bound_eps, 1e-9), rss_kib / 1024.0, workers);
  double cpu_ms_per_image = 1e3 * usage.cpu_seconds / std::max<double>(1.0, 2.0 * T * static_cast<double>(eps));
  std::printf(
      "  CPU: %.1f s over %.1f s wall (%.2f cores busy); %.3f ms CPU per image vs %.3f ms to decode it: "
      "%.1f%% of the decode bound in CPU terms (%.1f%% of the plain libjpeg-turbo decode)\n",
      usage.cpu_seconds, secs, usage.cpu_seconds / secs, cpu_ms_per_image, decode_cpu_ms,
      100.0 * decode_cpu_ms / std::max(cpu_ms_per_image, 1e-9), 100.0 * plain_ms / std::max(cpu_ms_per_image, 1e-9));
  if (!f.keep)
    fs::remove_all(base, ec);
  else
    fs::remove_all(output, ec);
  return {};
}

}  // namespace rold::bench
