#!/usr/bin/env bash
# Installs exactly the Debian 12 packages rold needs to build, test and run.
# Idempotent: prints nothing and touches nothing when every package is present.
set -euo pipefail

packages=(
  # toolchain
  build-essential cmake ninja-build pkg-config clang libclang-rt-14-dev
  # design card
  libeigen3-dev libopencv-dev libsundials-dev
  cyclonedds-dev cyclonedds-tools libddsc0debian libcycloneddsidl0
  libmujoco-dev libqhull-dev libosmesa6-dev
  # chosen libraries
  libprotobuf-dev protobuf-compiler libhdf5-dev libyaml-cpp-dev
  nlohmann-json3-dev libcli11-dev libzstd-dev zlib1g-dev libjpeg62-turbo-dev libssl-dev openssl
  libopenblas-dev
  # MPI (optional at build time; multi-process training and ingest)
  openmpi-bin libopenmpi-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev python3
)

missing=()
for p in "${packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  [[ "$status" == "install ok installed" ]] || missing+=("$p")
done
[[ ${#missing[@]} -eq 0 ]] && exit 0

echo "rold: installing ${#missing[@]} Debian packages: ${missing[*]}" >&2
sudo_cmd=()
[[ $(id -u) -eq 0 ]] || sudo_cmd=(sudo)
export DEBIAN_FRONTEND=noninteractive
"${sudo_cmd[@]}" apt-get update -qq
"${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
