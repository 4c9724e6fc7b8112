#!/usr/bin/env bash
# README command one: install what is missing, build (Release), run the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
./cmake/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build build --target rold
./build/tools/rold demo --output rold-demo --force "$@"
