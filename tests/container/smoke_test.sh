#!/usr/bin/env bash
# Container smoke test: build the image (deploy/build-image.sh), run it with
# --cpus 2 --memory 256m, call it from the host with graspctl (the paper's
# case, answer equal to graspctl --local), check /metrics and the image's
# health check, then SIGTERM it during a long call: the call completes,
# graspd drains and the container exits 0. Then deploy/compose.yaml: graspd
# plus Prometheus, which must scrape graspd's solve count.
#
# Usage (root, Debian 12): bash tests/container/smoke_test.sh [build-dir]
#   build-dir holds the host's graspctl (default: build; built if missing).
#   GRASPD_SKIP_IMAGE_BUILD=1 reuses an image already built.
set -euo pipefail
cd "$(dirname "$0")/../.."
BUILD="${1:-build}"
IMAGE="${GRASPD_IMAGE:-localhost/graspd:latest}"
export CONTAINERS_CONF="${CONTAINERS_CONF:-$PWD/deploy/container/containers.conf}"
PY=/usr/bin/python3
NAME="graspd-smoke-$$"
WORK="$(mktemp -d)"
passed=0
failed=0

PROJECT="graspd-smoke-compose-$$"
compose() { podman-compose -p "$PROJECT" -f deploy/compose.yaml "$@"; }
cleanup() {
  podman rm -f "$NAME" > /dev/null 2>&1 || true
  compose down > /dev/null 2>&1 || true
  podman network rm "${PROJECT}_default" > /dev/null 2>&1 || true
  rm -rf "$WORK"
}
trap cleanup EXIT

check() {  # check "what" command...
  local what="$1"; shift
  if "$@"; then
    echo "PASS $what"; passed=$((passed + 1))
  else
    echo "FAIL $what"; failed=$((failed + 1))
  fi
}

free_port() { $PY -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

if [ "${GRASPD_SKIP_IMAGE_BUILD:-0}" != 1 ]; then
  bash deploy/build-image.sh --with-prometheus
fi
GRASPCTL="$BUILD/client/graspctl/graspctl"
if [ ! -x "$GRASPCTL" ]; then
  cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release > /dev/null
  cmake --build "$BUILD" -j2 --target graspctl
fi

serving() {  # graspd at $ADDR answers SERVING within 10 s
  for _ in $(seq 100); do
    "$GRASPCTL" health --server "$ADDR" --timeout 1 > /dev/null 2>&1 && return 0
    sleep 0.1
  done
  return 1
}

GRPC_PORT="$(free_port)"
METRICS_PORT="$(free_port)"
ADDR="127.0.0.1:$GRPC_PORT"
podman run -d --name "$NAME" --cpus 2 --memory 256m -e GRASPD_GRPC_MEMORY_BYTES=67108864 \
  -p "127.0.0.1:$GRPC_PORT:50051" -p "127.0.0.1:$METRICS_PORT:9464" "$IMAGE" > /dev/null

check "graspd in the container is SERVING on $ADDR" serving

check "the image runs as the non-root user 10001" \
  test "$(podman exec "$NAME" id -u)" = 10001
check "the image's HEALTHCHECK passes" podman healthcheck run "$NAME"
check "memory and CPU limits are set (256 MiB, 2 CPUs)" test \
  "$(podman inspect "$NAME" --format '{{.HostConfig.Memory}} {{.HostConfig.NanoCpus}}')" = \
  "268435456 2000000000"

# The paper's case, remotely and locally: the same answer.
REQUEST=tests/data/paper_gravity_margin20.json
"$GRASPCTL" solve --server "$ADDR" --request "$REQUEST" --json > "$WORK/remote.json" || true
"$GRASPCTL" solve --local --request "$REQUEST" --json > "$WORK/local.json"
same_answer() {
  $PY - "$WORK/remote.json" "$WORK/local.json" <<'PYEOF'
import json, sys
remote, local = (json.load(open(p)) for p in sys.argv[1:3])
assert remote["status"] == "OPTIMAL", remote.get("status")
for a, b in zip(remote["forces"], local["forces"]):
    for key in ("tangent", "bitangent", "normal", "torsion"):
        assert abs(a.get(key, 0) - b.get(key, 0)) <= 1e-9 * (1 + abs(b.get(key, 0))), (key, a, b)
assert len(remote["forces"]) == len(local["forces"]) == 4
PYEOF
}
check "Solve from the host: the paper's case, OPTIMAL, equal to graspctl --local" same_answer

curl -sf "http://127.0.0.1:$METRICS_PORT/metrics" > "$WORK/metrics.txt" || true
check "/metrics counts the solve" grep -qE '^graspd_requests_total\{.*rpc="Solve".*\} [1-9]' "$WORK/metrics.txt"
check "/metrics has the solve-latency histogram" grep -q '^graspd_solve_duration_seconds_bucket' "$WORK/metrics.txt"

# SIGTERM during a long call (a 10^6-step flow streamed every 3rd step, ~2 s
# outside a container; 3 x 10^5 steps had come down to ~0.4 s, and a fixed
# 0.5 s wait found it ended), sent once the call streams: it completes.
$PY - "$REQUEST" "$WORK/long.json" <<'PYEOF'
import json, sys
r = json.load(open(sys.argv[1]))
# A floor keeps the flow inside the cones: its ending is an answer.
r["options"] = {"method": "GRADIENT_FLOW", "maxIterations": 1000000, "coldStart": True,
                "traceEvery": 3, "marginFloor": 0.0}
json.dump(r, open(sys.argv[2], "w"))
PYEOF
"$GRASPCTL" stream --server "$ADDR" --request "$WORK/long.json" --timeout 60 \
  > "$WORK/long-answer.txt" 2> "$WORK/long-error.txt" &
long_call=$!
for _ in $(seq 200); do  # until the call streams (admitted, running)
  [ -s "$WORK/long-answer.txt" ] && break
  sleep 0.05
done
podman stop -t 30 "$NAME" > /dev/null
long_rc=0
wait "$long_call" || long_rc=$?
completed() { test "$long_rc" = 0 && grep -q '^status: ' "$WORK/long-answer.txt"; }
check "the call in flight at SIGTERM completed (graspctl exit $long_rc)" completed
[ "$long_rc" = 0 ] || cat "$WORK/long-error.txt"
check "the container exited 0" test "$(podman inspect "$NAME" --format '{{.State.ExitCode}}')" = 0
podman logs "$NAME" > "$WORK/graspd.log" 2>&1
check "graspd logged the drain with the call in flight" grep -q 'draining (1 in flight' "$WORK/graspd.log"
check "graspd logged 'drained; exiting'" grep -q 'drained; exiting' "$WORK/graspd.log"

# compose: graspd + Prometheus on fresh host ports.
GRASPD_PORT="$(free_port)" GRASPD_METRICS_PORT="$(free_port)" PROMETHEUS_PORT="$(free_port)"
export GRASPD_PORT GRASPD_METRICS_PORT PROMETHEUS_PORT
compose up -d > "$WORK/compose-up.log" 2>&1 || cat "$WORK/compose-up.log"
ADDR="127.0.0.1:$GRASPD_PORT"
check "compose: graspd is SERVING on $ADDR" serving
"$GRASPCTL" solve --server "$ADDR" --request "$REQUEST" > /dev/null || true
scraped() {  # Prometheus has graspd's Solve count (scrape interval 5 s)
  local query='sum(graspd_requests_total{job="graspd",rpc="Solve",code="OK"})'
  for _ in $(seq 60); do
    if curl -sf "http://127.0.0.1:$PROMETHEUS_PORT/api/v1/query" --data-urlencode "query=$query" |
        $PY -c 'import json,sys; r=json.load(sys.stdin)["data"]["result"]; sys.exit(0 if r and float(r[0]["value"][1]) >= 1 else 1)'; then
      return 0
    fi
    sleep 1
  done
  return 1
}
check "compose: Prometheus scrapes graspd (Solve count >= 1)" scraped
compose down > /dev/null 2>&1
check "compose: down removes the containers" \
  test -z "$(podman ps -a --filter "label=io.podman.compose.project=$PROJECT" --format '{{.Names}}')"

echo "$passed passed, $failed failed"
test "$failed" = 0
