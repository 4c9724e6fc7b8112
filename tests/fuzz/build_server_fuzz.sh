# build_server_fuzz.sh, sourced by fuzz_hours.sh with $src, $build, $cmake and $generator set:
# the server_requests libFuzzer target needs the server and the trainer compiled with it, so
# this configures the whole project with clang++ in $build/server (ROLD_FUZZ=ON,
# ROLD_SANITIZE=address,undefined,fuzzer-no-link: ASan, UBSan and libFuzzer's coverage in
# every rold library), builds server_requests_fuzz and its replay driver only, and links both
# into $build/tree, beside the parsers' targets. Exit 77 (skip) without clang++, 1 on a failed
# build.
clang=$(command -v clang++) && cc=$(command -v clang) || { echo "no clang++: skipped"; exit 77; }
mkdir -p "$build/tree"
if ! "$cmake" -S "$src" -B "$build/server" -G "$generator" -DCMAKE_BUILD_TYPE=None \
     -DCMAKE_C_COMPILER="$cc" -DCMAKE_CXX_COMPILER="$clang" -DCMAKE_CXX_FLAGS="-O1 -gline-tables-only" \
     -DROLD_FUZZ=ON -DROLD_SANITIZE=address,undefined,fuzzer-no-link > "$build/server-configure.log" 2>&1; then
  tail -30 "$build/server-configure.log"; echo "FAIL: configuring the sanitized server build"; exit 1
fi
if ! "$cmake" --build "$build/server" --target server_requests_fuzz server_requests_fuzz_replay \
     > "$build/server-build.log" 2>&1; then
  grep -B2 -A8 "error" "$build/server-build.log" | head -60; echo "FAIL: building the server's fuzz target"; exit 1
fi
for b in server_requests_fuzz server_requests_fuzz_replay; do
  ln -sf "$(cd "$build/server/tests/fuzz" && pwd)/$b" "$build/tree/$b"
done
