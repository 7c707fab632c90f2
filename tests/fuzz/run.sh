#!/usr/bin/env bash
# Builds the fuzz targets with clang, AddressSanitizer and
# UndefinedBehaviorSanitizer and runs them for a bounded time each (default
# 60 s) on a seed corpus of the test requests. Exits non-zero on any finding
# (the input that found it is kept in BUILD/artifacts/).
# Usage: bash tests/fuzz/run.sh [seconds] [target]
#   target: solve_request_fuzzer (the default): bytes -> SolveRequest ->
#             validation -> the core;
#           solve_service_fuzzer: bytes -> SolveRequest -> graspd's
#             SolveService (limits, warm-start cache, solve, metrics);
#           all: each in turn.
#   seconds 0: build only.
# Environment: FUZZ_BUILD_DIR (default build-fuzz), FUZZ_JOBS (build jobs,
# default 2).
set -euo pipefail
cd "$(dirname "$0")/../.."
SECONDS_TO_RUN="${1:-60}"
TARGET="${2:-solve_request_fuzzer}"
BUILD="${FUZZ_BUILD_DIR:-build-fuzz}"
case "$TARGET" in
  all) TARGETS=(solve_request_fuzzer solve_service_fuzzer) ;;
  solve_request_fuzzer | solve_service_fuzzer) TARGETS=("$TARGET") ;;
  *)
    echo "run.sh: unknown target '$TARGET' (solve_request_fuzzer, solve_service_fuzzer, all)" >&2
    exit 2
    ;;
esac
SAN="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
CC=clang CXX=clang++ cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DGRASPD_FUZZ=ON -DGRASPD_BUILD_TESTS=OFF \
  -DCMAKE_CXX_FLAGS="$SAN -fsanitize=fuzzer-no-link" \
  -DCMAKE_EXE_LINKER_FLAGS="$SAN"
cmake --build "$BUILD" -j"${FUZZ_JOBS:-2}" --target "${TARGETS[@]}"
if [ "$SECONDS_TO_RUN" = 0 ]; then exit 0; fi
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
mkdir -p "$BUILD/artifacts"
for target in "${TARGETS[@]}"; do
  CORPUS="$BUILD/corpus-$target"
  mkdir -p "$CORPUS"
  cp tests/data/*.json "$CORPUS/"
  echo "== $target: $SECONDS_TO_RUN s"
  "$BUILD/tests/fuzz/$target" "$CORPUS" -max_total_time="$SECONDS_TO_RUN" \
    -max_len=65536 -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$BUILD/artifacts/$target-"
done
