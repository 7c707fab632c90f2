#!/bin/bash
# Alternating runs of several builds on a shared machine: each DIR holds a
# build's core_benchmark and plain_solve; every round runs BM_Newton (with
# core_benchmark's mallopt, then with GRASPD_DEFAULT_MALLOC=1) and
# plain_solve of each build in turn. Prints medians over the rounds.
#
#   tests/bench/compare_builds.sh ROUNDS DIR...
set -euo pipefail
rounds=$1
shift
out=$(mktemp -d)
for ((r = 0; r < rounds; r++)); do
  for dir in "$@"; do
    name=$(basename "$dir")
    "$dir/core_benchmark" --benchmark_filter='BM_Newton/' --benchmark_format=csv 2>/dev/null |
      grep '^"BM_Newton' >>"$out/bench_$name"
    GRASPD_DEFAULT_MALLOC=1 "$dir/core_benchmark" --benchmark_filter='BM_Newton/' \
      --benchmark_format=csv 2>/dev/null | grep '^"BM_Newton' >>"$out/glibc_$name"
    "$dir/plain_solve" 9 | tail -n +2 >>"$out/plain_$name"
  done
done
python3 - "$out" "$@" <<'PY'
import collections, os, statistics, sys

out, dirs = sys.argv[1], sys.argv[2:]

def bench(path):  # k -> (wall, cpu) lists, from the CSV's real_time, cpu_time
    d = collections.defaultdict(lambda: ([], []))
    for line in open(path):
        f = line.split(',')
        k = int(f[0].strip('"').split('/')[1])
        d[k][0].append(float(f[2]))
        d[k][1].append(float(f[3]))
    return d

def plain(path):  # k -> 4 lists: free wall, free cpu, Solver wall, Solver cpu
    d = collections.defaultdict(lambda: ([], [], [], []))
    for line in open(path):
        f = line.split()
        for j in range(min(4, len(f) - 1)):
            d[int(f[0])][j].append(float(f[1 + j]))
    return d

def med(v):
    return f'{statistics.median(v):.1f}' if v else '-'

print('medians, us: BM_Newton wall/cpu | glibc defaults wall/cpu | '
      'plain Solve() wall/cpu | plain Solver::Solve wall/cpu')
for dir in dirs:
    name = os.path.basename(dir)
    b, g, p = bench(f'{out}/bench_{name}'), bench(f'{out}/glibc_{name}'), plain(f'{out}/plain_{name}')
    for k in sorted(b):
        print(f'{name:>12} k={k:<4} {med(b[k][0])}/{med(b[k][1])} | {med(g[k][0])}/{med(g[k][1])} | '
              f'{med(p[k][0])}/{med(p[k][1])} | {med(p[k][2])}/{med(p[k][3])}')
PY
rm -r "$out"
