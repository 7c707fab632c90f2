#!/usr/bin/env bash
# Builds the graspd container image with no registry at all:
#   1. debootstrap a minimal Debian bookworm from Debian's mirror (once; cached),
#   2. import it as an image with `buildah from scratch`,
#   3. build deploy/Containerfile on top of it with --pull=never.
# Run as root on Debian 12 with buildah, podman, runc and debootstrap
# (deploy/install-deps.sh installs them).
#
# Usage: bash deploy/build-image.sh [--with-prometheus]
#   -> localhost/graspd:latest and localhost/graspd-haproxy:latest (the
#      affinity proxy of deploy/compose.yaml and deploy/k8s, from Debian's
#      haproxy package); with --with-prometheus also
#      localhost/graspd-prometheus:latest (Debian's prometheus package)
# Environment: GRASPD_IMAGE (tag), GRASPD_BASE_IMAGE (tag of the base),
#   DEBIAN_MIRROR (default http://deb.debian.org/debian),
#   GRASPD_IMAGE_WORK (default /var/tmp/graspd-image: the rootfs tarball).
set -euo pipefail
cd "$(dirname "$0")/.."

IMAGE="${GRASPD_IMAGE:-localhost/graspd:latest}"
BASE="${GRASPD_BASE_IMAGE:-localhost/graspd-base:bookworm}"
MIRROR="${DEBIAN_MIRROR:-http://deb.debian.org/debian}"
WORK="${GRASPD_IMAGE_WORK:-/var/tmp/graspd-image}"
WITH_PROMETHEUS=0
for arg in "$@"; do
  case "$arg" in
    --with-prometheus) WITH_PROMETHEUS=1 ;;
    *) echo "build-image.sh: unknown argument '$arg' (usage: build-image.sh [--with-prometheus])" >&2; exit 2 ;;
  esac
done
export CONTAINERS_CONF="${CONTAINERS_CONF:-$PWD/deploy/container/containers.conf}"

for tool in debootstrap buildah podman runc; do
  if ! command -v "$tool" > /dev/null; then
    echo "build-image.sh: '$tool' is not installed (bash deploy/install-deps.sh)" >&2
    exit 1
  fi
done
if [ "$(id -u)" -ne 0 ]; then
  echo "build-image.sh: run as root (debootstrap and rootful buildah)" >&2
  exit 1
fi

if buildah inspect --type image "$BASE" > /dev/null 2>&1; then
  echo "== base image $BASE already present"
else
  mkdir -p "$WORK"
  tarball="$WORK/bookworm-minbase.tar"
  if [ ! -s "$tarball" ]; then
    echo "== debootstrap bookworm (minbase) from $MIRROR"
    rootfs="$WORK/rootfs"
    rm -rf "$rootfs"
    debootstrap --variant=minbase bookworm "$rootfs" "$MIRROR"
    # The same suites the host builds with: point releases and security fixes.
    cat > "$rootfs/etc/apt/sources.list" <<SOURCES
deb $MIRROR bookworm main
deb $MIRROR bookworm-updates main
deb http://deb.debian.org/debian-security bookworm-security main
SOURCES
    # Smaller image, and no documentation the service never reads.
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/* \
      "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/locale/*
    tar --numeric-owner -C "$rootfs" -cf "$tarball.tmp" .
    mv "$tarball.tmp" "$tarball"
    rm -rf "$rootfs"
  fi
  echo "== importing the rootfs as $BASE (buildah from scratch)"
  ctr="$(buildah from scratch)"
  trap 'buildah rm "$ctr" > /dev/null 2>&1 || true' EXIT
  buildah add "$ctr" "$tarball" /
  buildah config --env PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    --cmd /bin/bash --label org.opencontainers.image.description="Debian bookworm minbase (debootstrap)" "$ctr"
  buildah commit --rm "$ctr" "$BASE"
  trap - EXIT
fi

echo "== building $IMAGE from deploy/Containerfile"
# Docker format keeps the HEALTHCHECK (OCI image config has no such field).
buildah build --pull=never --format docker --layers \
  --build-arg BASE_IMAGE="$BASE" -f deploy/Containerfile -t "$IMAGE" .
echo "== building localhost/graspd-haproxy:latest from deploy/haproxy/Containerfile"
buildah build --pull=never --format docker --layers \
  --build-arg BASE_IMAGE="$BASE" -f deploy/haproxy/Containerfile \
  -t localhost/graspd-haproxy:latest deploy/haproxy
if [ "$WITH_PROMETHEUS" = 1 ]; then
  echo "== building localhost/graspd-prometheus:latest from deploy/prometheus/Containerfile"
  buildah build --pull=never --format docker --layers \
    --build-arg BASE_IMAGE="$BASE" -f deploy/prometheus/Containerfile \
    -t localhost/graspd-prometheus:latest deploy/prometheus
fi
buildah images --filter reference='localhost/graspd*'
