#!/usr/bin/env bash
# The load test (slow: about 11 minutes with the default 10-minute soak).
# Usage: bash tests/load/run.sh [--soak-seconds N]; writes docs/load-test.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
cmake --build build -j2 --target graspd graspctl graspclient
exec /usr/bin/python3 tests/load/load_test.py --build build "$@"
