# build_standalone.sh, sourced by run_libfuzzer.sh and fuzz_hours.sh with $src, $build, $cmake
# and $generator set: configures and builds tests/fuzz/standalone with clang++ in $build/tree
# (exit 77, skip, without clang++; exit 1 on a failed build or a warning). The targets it
# built are listed one per line in $build/tree/targets.txt (from fuzz_targets.cmake).
clang=$(command -v clang++) && cc=$(command -v clang) || { echo "no clang++: skipped"; exit 77; }
mkdir -p "$build"
if ! "$cmake" -S "$src/tests/fuzz/standalone" -B "$build/tree" -G "$generator" -DCMAKE_BUILD_TYPE=None \
     -DCMAKE_C_COMPILER="$cc" -DCMAKE_CXX_COMPILER="$clang" -DROLD_SOURCE_DIR="$src" > "$build/configure.log" 2>&1; then
  cat "$build/configure.log"; echo "FAIL: configuring the clang fuzz build"; exit 1
fi
if ! "$cmake" --build "$build/tree" > "$build/build.log" 2>&1; then
  tail -50 "$build/build.log"; echo "FAIL: building the clang fuzz targets"; exit 1
fi
if grep -q "warning:" "$build/build.log"; then
  grep -A3 "warning:" "$build/build.log"; echo "FAIL: warnings in the clang fuzz build"; exit 1
fi
targets=$(cat "$build/tree/targets.txt")
