#!/bin/sh
# run_libfuzzer.sh SOURCE_DIR BUILD_DIR SECONDS [CMAKE] [GENERATOR]
# Builds tests/fuzz/standalone with clang++ in BUILD_DIR, writes each target's seed corpus
# (made by code), and runs each libFuzzer target for SECONDS over its seeds and the corpus
# kept in the repository (tests/fuzz/corpus/<target>/, read only). Exit 77 (skip) without clang++;
# non-zero when a target crashes, leaks, trips a sanitizer or fails a FUZZ_CHECK.
set -u
src=$1 build=$2 seconds=$3 cmake=${4:-cmake} generator=${5:-Ninja}
. "$src/tests/fuzz/build_standalone.sh"
status=0
for t in $targets; do
  corpus=$build/corpus/$t
  rm -rf "$corpus" && mkdir -p "$corpus/new" "$build/artifacts"
  "$build/tree/${t}_fuzz_replay" --write-seeds "$corpus/seeds" || { echo "FAIL: seeds of $t"; exit 1; }
  # The seeds and deterministic mutations first, under ASan + UBSan: reproducible findings.
  # (Few for the record reader: each input costs it an 8 MiB buffer, slow under ASan; and for
  # robomimic, whose every input is an HDF5 file opened by libhdf5, which hangs on a mutation
  # between 500 and 1000: tests/fuzz/known/, docs/reliability.md.)
  iterations=20000; [ "$t" = record_reader ] && iterations=100; [ "$t" = robomimic ] && iterations=500
  kept=; [ -d "$src/tests/fuzz/corpus/$t" ] && kept=$src/tests/fuzz/corpus/$t
  how=--corpus; [ "$t" = robomimic ] && how=--replay  # its kept files replayed, not mutated (tests/fuzz/CMakeLists.txt)
  if ! "$build/tree/${t}_fuzz_replay" --iterations $iterations --max-seconds 60 ${kept:+$how "$kept"} \
       > "$build/$t.replay.log" 2>&1; then
    tail -30 "$build/$t.replay.log"; echo "FAIL: $t replay under ASan + UBSan"; status=1; continue
  fi
  tail -1 "$build/$t.replay.log"
  # libhdf5 1.10 itself hangs, overflows a heap buffer or allocates gigabytes on corrupt files
  # within seconds (docs/reliability.md): robomimic's libFuzzer run is fuzz_hours.sh's, not
  # this test's, which would fail on libhdf5 at random.
  if [ "$t" = robomimic ]; then echo "== $t: no libFuzzer run here (libhdf5; tests/reliability/fuzz_hours.sh)"; continue; fi
  # A fixed -seed: each run walks the same sequence of mutations, so what it finds (within
  # SECONDS' prefix of it) reproduces; the random search is fuzz_hours.sh's.
  echo "== $t: libFuzzer for $seconds s (seed 1)"
  if "$build/tree/${t}_fuzz" -seed=1 -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
       -print_final_stats=1 -artifact_prefix="$build/artifacts/$t-" "$corpus/new" "$corpus/seeds" $kept \
       > "$build/$t.log" 2>&1; then
    grep -E "^(#[0-9]+ *DONE|stat::number_of_executed_units|stat::peak_rss_mb)" "$build/$t.log"
  else
    tail -60 "$build/$t.log"; echo "FAIL: $t crashed; the input is in $build/artifacts/"; status=1
  fi
done
exit $status
