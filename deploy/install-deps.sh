#!/usr/bin/env bash
# Installs graspd's build and test dependencies from Debian's packages
# (Debian 12 bookworm). Run as root, or with sudo available.
set -euo pipefail

PACKAGES=(
  build-essential cmake pkg-config
  libeigen3-dev
  protobuf-compiler libprotobuf-dev
  libgrpc++-dev protobuf-compiler-grpc grpc-proto
  libspdlog-dev prometheus-cpp-dev libcli11-dev
  libgtest-dev libbenchmark-dev
  clang libclang-rt-14-dev
  prometheus haproxy
  curl openssl nghttp2-client
  gnuplot-nox chromium
  python3 python3-grpcio python3-protobuf python3-numpy python3-pytest python3-setuptools python3-wheel python3-venv python3-pip
)

# Container image build and smoke test (deploy/build-image.sh,
# tests/container/smoke_test.sh): buildah/podman with runc (crun fails on
# these VMs' hybrid cgroups), debootstrap for the base image, podman-compose;
# catatonit for the pods of `podman kube play` (tests/k8s: their infra
# container's init, built locally instead of pulled).
CONTAINER_PACKAGES=(
  buildah podman runc debootstrap podman-compose netavark aardvark-dns
  containernetworking-plugins slirp4netns fuse-overlayfs uidmap catatonit
)
# deploy/k8s is rendered with `kubectl kustomize` (tests/manifests); Debian's
# kubernetes-client only where no other kubectl is installed (it conflicts).
if ! command -v kubectl > /dev/null; then PACKAGES+=(kubernetes-client); fi
PACKAGES+=(python3-yaml "${CONTAINER_PACKAGES[@]}")

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update
$SUDO apt-get install -y --no-install-recommends "${PACKAGES[@]}"
