#!/usr/bin/env bash
# Builds the fuzz target with clang, AddressSanitizer and
# UndefinedBehaviorSanitizer and runs it for a bounded time (default 60 s)
# on a seed corpus of the test requests. Exits non-zero on any finding.
# Usage: bash tests/fuzz/run.sh [seconds]
set -euo pipefail
cd "$(dirname "$0")/../.."
SECONDS_TO_RUN="${1:-60}"
BUILD=build-fuzz
SAN="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
CC=clang CXX=clang++ cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DGRASPD_FUZZ=ON -DGRASPD_BUILD_TESTS=OFF \
  -DCMAKE_CXX_FLAGS="$SAN -fsanitize=fuzzer-no-link" \
  -DCMAKE_EXE_LINKER_FLAGS="$SAN"
cmake --build "$BUILD" -j2 --target solve_request_fuzzer
CORPUS="$BUILD/corpus"
mkdir -p "$CORPUS"
cp tests/data/*.json "$CORPUS/"
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
"$BUILD/tests/fuzz/solve_request_fuzzer" "$CORPUS" -max_total_time="$SECONDS_TO_RUN" \
  -max_len=65536 -timeout=10 -rss_limit_mb=2048 -print_final_stats=1
