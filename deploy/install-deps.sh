#!/usr/bin/env bash
# Installs graspd's build and test dependencies from Debian's packages
# (Debian 12 bookworm). Run as root, or with sudo available.
set -euo pipefail

PACKAGES=(
  build-essential cmake pkg-config
  libeigen3-dev
  protobuf-compiler libprotobuf-dev
  libgrpc++-dev protobuf-compiler-grpc grpc-proto
  libspdlog-dev prometheus-cpp-dev
  libgtest-dev libbenchmark-dev
  clang libclang-rt-14-dev
  prometheus
  curl openssl
  gnuplot-nox chromium
  python3 python3-grpcio python3-protobuf python3-numpy python3-pytest
)

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update
$SUDO apt-get install -y --no-install-recommends "${PACKAGES[@]}"
