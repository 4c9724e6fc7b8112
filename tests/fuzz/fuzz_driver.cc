// Replay driver for a fuzz target in builds without libFuzzer (gcc, CI): runs the target's
// seed corpus (made by code, seed_corpus.cc) and a bounded number of deterministic random
// mutations of it — bit flips, byte edits, truncations, erasures, insertions, in-input and
// cross-input splices, and for TFRecord inputs length edits with a recomputed header CRC.
// A crash or a failed FUZZ_CHECK aborts the process, which fails the test.
//
//   <target>_replay [--iterations N] [--seed S] [--max-seconds T]   seeds + N mutations
//                   [--corpus DIR]...   with the files of DIR (the kept corpus, regression
//                                       inputs) replayed and mutated as seeds too
//                   [--replay DIR]...   the files of DIR replayed, not mutated (robomimic:
//                                       mutations of its corrupt files reach libhdf5's hangs)
//                   [--save-last FILE]  each input written to FILE before it runs: after
//                                       a crash or a hang, FILE holds the culprit
//   <target>_replay FILE...                                         replay saved inputs
//   <target>_replay --write-seeds DIR                               write the seeds as files
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "rold/shards/crc32c.h"
#include "seed_corpus.h"
#include "tfds_seeds.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

#ifndef ROLD_FUZZ_SEEDS
#error "define ROLD_FUZZ_SEEDS to the seed function of the target (seed_corpus.h, tfds_seeds.h)"
#endif
#ifndef ROLD_FUZZ_FRAMED
#define ROLD_FUZZ_FRAMED 0
#endif

namespace {

std::string g_save_last;

void run(const std::string& input) {
  if (!g_save_last.empty()) std::ofstream(g_save_last, std::ios::binary | std::ios::trunc) << input;
  // A copy of exactly the input's size, so that reads past its end are caught by sanitizers.
  std::vector<uint8_t> buf(input.begin(), input.end());
  LLVMFuzzerTestOneInput(buf.empty() ? nullptr : buf.data(), buf.size());
}

class Mutator {
 public:
  explicit Mutator(uint64_t seed) : rng_(seed) {}

  std::string mutate(const std::vector<std::string>& corpus) {
    std::string s = corpus[below(corpus.size())];
    const int edits = 1 + static_cast<int>(below(4));
    for (int i = 0; i < edits; ++i) edit(&s, corpus);
    return s;
  }

 private:
  uint64_t below(uint64_t n) { return n == 0 ? 0 : rng_() % n; }

  void edit(std::string* s, const std::vector<std::string>& corpus) {
    static constexpr uint8_t kInteresting[] = {0x00, 0x01, 0x02, 0x07, 0x08, 0x0a, 0x12, 0x1a, 0x7f, 0x80, 0xff};
    const size_t n = s->size();
    switch (below(ROLD_FUZZ_FRAMED ? 10 : 9)) {
      case 0:  // one bit
        if (n) (*s)[below(n)] ^= static_cast<char>(1u << below(8));
        break;
      case 1:  // a random byte
        if (n) (*s)[below(n)] = static_cast<char>(rng_());
        break;
      case 2:  // an interesting byte (tags, lengths, varint continuation)
        if (n) (*s)[below(n)] = static_cast<char>(kInteresting[below(sizeof kInteresting)]);
        break;
      case 3:  // truncate
        s->resize(below(n + 1));
        break;
      case 4:  // erase a range
        if (n) s->erase(below(n), 1 + below(16));
        break;
      case 5: {  // insert random bytes
        std::string ins(1 + below(8), '\0');
        for (char& c : ins) c = static_cast<char>(rng_());
        s->insert(below(n + 1), ins);
        break;
      }
      case 6:  // duplicate a range in place
        if (n) {
          size_t at = below(n), len = 1 + below(std::min<size_t>(n - at, 64));
          s->insert(below(n + 1), s->substr(at, len));
        }
        break;
      case 7: {  // splice: a prefix of this input and a suffix of another
        const std::string& other = corpus[below(corpus.size())];
        *s = s->substr(0, below(n + 1)) + other.substr(below(other.size() + 1));
        break;
      }
      case 8:  // a multi-byte varint-looking run
        if (n) {
          size_t at = below(n);
          for (size_t k = at; k < n && k < at + 1 + below(11); ++k) (*s)[k] = static_cast<char>(0x80 | rng_());
        }
        break;
      case 9:  // TFRecord: rewrite the first record's length, with a header CRC that holds
        if (n >= 12) {
          uint64_t len = 0;
          std::memcpy(&len, s->data(), 8);
          switch (below(4)) {
            case 0:
              len += 1;
              break;
            case 1:
              len -= 1;
              break;
            case 2:
              len = rng_();
              break;
            default:
              len = below(n + 8);
              break;
          }
          std::memcpy(s->data(), &len, 8);
          uint32_t crc = rold::shards::crc32c_mask(rold::shards::crc32c(s->data(), 8));
          std::memcpy(s->data() + 8, &crc, 4);
        }
        break;
    }
  }

  std::mt19937_64 rng_;
};

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace

int main(int argc, char** argv) {
  uint64_t iterations = 20000, seed = 20261213;
  double max_seconds = 60;
  std::vector<std::string> files, corpus_dirs, replay_dirs;
  std::string write_dir;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", a.c_str());
        std::exit(1);
      }
      return argv[++i];
    };
    if (a == "--iterations")
      iterations = std::stoull(value());
    else if (a == "--seed")
      seed = std::stoull(value());
    else if (a == "--max-seconds")
      max_seconds = std::stod(value());
    else if (a == "--save-last")
      g_save_last = value();
    else if (a == "--corpus")
      corpus_dirs.push_back(value());
    else if (a == "--replay")
      replay_dirs.push_back(value());
    else if (a == "--write-seeds")
      write_dir = value();
    else if (a.starts_with("-")) {
      std::fprintf(stderr, "unknown flag %s\n", a.c_str());
      return 1;
    } else {
      files.push_back(a);
    }
  }
  std::vector<std::string> seeds = rold::fuzz::ROLD_FUZZ_SEEDS();
  if (!write_dir.empty()) {
    std::filesystem::create_directories(write_dir);
    for (size_t i = 0; i < seeds.size(); ++i) {
      std::ofstream out(std::filesystem::path(write_dir) / ("seed-" + std::to_string(i)), std::ios::binary);
      out.write(seeds[i].data(), static_cast<std::streamsize>(seeds[i].size()));
    }
    std::printf("wrote %zu seeds to %s\n", seeds.size(), write_dir.c_str());
    return 0;
  }
  if (!files.empty()) {
    for (const std::string& f : files) {
      std::printf("replaying %s\n", f.c_str());
      run(slurp(f));
    }
    return 0;
  }
  const size_t made = seeds.size();
  auto read_dir = [](const std::string& dir, std::vector<std::string>* out) {
    std::vector<std::filesystem::path> kept;  // sorted: the same order on every machine
    for (const auto& e : std::filesystem::directory_iterator(dir))
      if (e.is_regular_file()) kept.push_back(e.path());
    std::sort(kept.begin(), kept.end());
    for (const auto& p : kept) out->push_back(slurp(p));
  };
  for (const std::string& dir : corpus_dirs) read_dir(dir, &seeds);
  std::vector<std::string> replayed;
  for (const std::string& dir : replay_dirs) read_dir(dir, &replayed);
  const auto t0 = std::chrono::steady_clock::now();
  for (const std::string& s : seeds) run(s);
  for (const std::string& s : replayed) run(s);
  Mutator m(seed);
  uint64_t done = 0;
  for (; done < iterations; ++done) {
    run(m.mutate(seeds));
    if (done % 256 == 0 && std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > max_seconds) {
      std::fprintf(stderr, "time budget of %.0f s reached after %llu mutations (of %llu)\n", max_seconds,
                   static_cast<unsigned long long>(done), static_cast<unsigned long long>(iterations));
      break;  // a slow machine is not a bug, unless it is very slow (below)
    }
  }
  if (done < iterations / 10) {
    std::fprintf(stderr, "only %llu mutations in the time budget: the parsers have become very slow\n",
                 static_cast<unsigned long long>(done));
    return 1;
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("%zu seeds, %zu kept inputs and %llu mutations (seed %llu) ran clean in %.2f s\n", made,
              seeds.size() - made + replayed.size(),
              static_cast<unsigned long long>(done), static_cast<unsigned long long>(seed), secs);
  return 0;
}
