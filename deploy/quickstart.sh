#!/usr/bin/env bash
# Installs the dependencies, builds, starts graspd on 127.0.0.1:50051 and
# solves the paper's gravity example through it with graspctl (the Python
# package is assembled in build/python too, for PYTHONPATH=build/python).
# graspd keeps running afterwards; stop it with: kill $(cat build/graspd.pid)
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install-deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j2 --target graspd graspctl graspclient
./build/server/graspd --listen 127.0.0.1:50051 --metrics-listen 127.0.0.1:9464 \
  > build/graspd.log 2>&1 &
echo $! > build/graspd.pid
for _ in $(seq 100); do
  ./build/client/graspctl/graspctl health --server 127.0.0.1:50051 > /dev/null 2>&1 && break
  sleep 0.1
done
./build/client/graspctl/graspctl solve --server 127.0.0.1:50051 \
  --request tests/data/paper_gravity_margin0.json
echo
echo "graspd is serving on 127.0.0.1:50051 (metrics: http://127.0.0.1:9464/metrics, pid $(cat build/graspd.pid))"
