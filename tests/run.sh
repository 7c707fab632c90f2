#!/usr/bin/env bash
# Builds everything and runs every test (unit, end to end, graspd
# integration). Usage: bash tests/run.sh [build-dir]
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD="${1:-build}"
# The Node.js client's dependencies, exactly as locked (npm registry).
if command -v npm > /dev/null; then
  (cd client/node && npm ci --no-audit --no-fund --loglevel=error)
fi
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release
cmake --build "$BUILD" -j2
ctest --test-dir "$BUILD" --output-on-failure -j2
