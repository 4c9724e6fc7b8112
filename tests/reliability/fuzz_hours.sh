#!/bin/sh
# fuzz_hours.sh SOURCE_DIR BUILD_DIR [SECONDS] [RUNS] [TARGET...]   (issue 17, item 4)
# The long libFuzzer run: builds tests/fuzz/standalone with clang++ (ASan + UBSan) in
# BUILD_DIR (and, for server_requests, the whole project sanitized in BUILD_DIR/server:
# tests/fuzz/build_server_fuzz.sh), then runs each target (default: every one the builds list,
# server_requests last) one at a time under
# `nice -n 19` until RUNS executions (default 10,000,000) or SECONDS (default 3600), whichever
# comes first, over the seeds made by code and the corpus kept in tests/fuzz/corpus/<target>/.
# Prints one row per target: executions, seconds, libFuzzer's cov: and ft:, crashes; the rows
# are appended to BUILD_DIR/hours/table.md, each run's log is BUILD_DIR/hours/<target>.log and
# a crashing input is in BUILD_DIR/hours/artifacts/. With FUZZ_MERGE=1 the inputs that add
# coverage beyond the seeds and the kept corpus are merged (-merge=1) into the kept corpus.
# FUZZ_NO_BUILD=1 runs the binaries already in BUILD_DIR/tree (TARGETs then required).
# FUZZ_FORK=1 runs each target in libFuzzer's fork mode, going on past crashes, timeouts and
# out-of-memory inputs (each still saved in artifacts/ and counted): for robomimic, whose
# runs libhdf5's own hangs and overflows would otherwise end within minutes
# (docs/reliability.md); every saved input is then triaged by hand. FUZZ_TIMEOUT (default 10)
# is libFuzzer's -timeout in seconds, which is wall time: on a machine whose cores other
# work takes, a starved process can time out on an input that runs in a second alone (re-run
# each timeout input alone before calling it a hang).
# Exit 1 when a target crashed, leaked, timed out or failed a FUZZ_CHECK.
set -u
src=$(cd "$1" && pwd) build=$2 seconds=${3:-3600} runs=${4:-10000000}
shift 2; [ $# -gt 0 ] && shift; [ $# -gt 0 ] && shift
cmake=${CMAKE:-cmake} generator=${GENERATOR:-Ninja}
if [ "${FUZZ_NO_BUILD:-0}" = 1 ]; then targets=$*; else . "$src/tests/fuzz/build_standalone.sh"; targets="$targets server_requests"; fi
[ $# -gt 0 ] && targets=$*
# The server's requests need the whole project compiled with the sanitizers (a build of its own).
case " $targets " in *" server_requests "*) [ "${FUZZ_NO_BUILD:-0}" = 1 ] || . "$src/tests/fuzz/build_server_fuzz.sh" ;; esac
out=$build/hours
mkdir -p "$out/artifacts"
[ -f "$out/table.md" ] || printf '| target | executions | seconds | cov | ft | crashes |\n|---|---|---|---|---|---|\n' > "$out/table.md"
status=0
for t in $targets; do
  bin=$build/tree/${t}_fuzz
  [ -x "$bin" ] || { echo "FAIL: no libFuzzer target $t"; status=1; continue; }
  seeds=$out/$t/seeds work=$out/$t/work kept=$src/tests/fuzz/corpus/$t
  rm -rf "$out/$t" && mkdir -p "$work"
  "$build/tree/${t}_fuzz_replay" --write-seeds "$seeds" > /dev/null || { echo "FAIL: seeds of $t"; exit 1; }
  dirs="$seeds"; [ -d "$kept" ] && dirs="$dirs $kept"
  rm -f "$out/artifacts/$t-"*
  start=$(date +%s)
  fork=; [ "${FUZZ_FORK:-0}" = 1 ] && fork="-fork=1 -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1"
  nice -n 19 "$bin" -runs="$runs" -max_total_time="$seconds" -timeout="${FUZZ_TIMEOUT:-10}" -rss_limit_mb=2048 -max_len=65536 $fork \
    -print_final_stats=1 -artifact_prefix="$out/artifacts/$t-" "$work" $dirs > "$out/$t.log" 2>&1
  rc=$?
  took=$(( $(date +%s) - start ))
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$out/$t.log" | tail -1)
  last=$(grep -E '^#[0-9]+.*cov: [0-9]+ ft: [0-9]+' "$out/$t.log" | tail -1)
  cov=$(echo "$last" | sed -n 's/.*cov: \([0-9]*\).*/\1/p')
  ft=$(echo "$last" | sed -n 's/.*ft: \([0-9]*\).*/\1/p')
  # crash-, leak-, timeout-, oom- inputs; a slow-unit- one is only the slowest input seen
  crashes=$(find "$out/artifacts" -name "$t-*" ! -name "$t-slow-unit-*" | wc -l)
  [ -z "$execs" ] && execs=$(echo "$last" | sed -n 's/^#\([0-9]*\).*/\1/p')
  row="| $t | ${execs:-?} | $took | ${cov:-?} | ${ft:-?} | $crashes |"
  echo "$row" | tee -a "$out/table.md"
  if [ $rc -ne 0 ] || [ "$crashes" -ne 0 ]; then
    grep -E "ERROR|SUMMARY|fuzz invariant" "$out/$t.log" | head -5
    echo "FAIL: $t (exit $rc); the inputs are in $out/artifacts/"; status=1
  fi
  if [ "${FUZZ_MERGE:-0}" = 1 ]; then
    # What the run found beyond the seeds and the kept corpus, minimized into the kept corpus.
    merged=$out/$t/merged
    mkdir -p "$merged" "$kept"
    cp "$seeds"/* "$merged"/ 2>/dev/null; cp "$kept"/* "$merged"/ 2>/dev/null
    nice -n 19 "$bin" -merge=1 -timeout=10 -rss_limit_mb=2048 -max_len=65536 "$merged" "$work" > "$out/$t.merge.log" 2>&1
    added=0
    for f in "$merged"/*; do
      n=$(basename "$f")
      case $n in seed-*) continue ;; esac
      [ -e "$kept/$n" ] || { cp "$f" "$kept/$n"; added=$((added + 1)); }
    done
    echo "   $t: $added inputs merged into tests/fuzz/corpus/$t ($(ls "$kept" | wc -l) kept)"
  fi
done
exit $status
