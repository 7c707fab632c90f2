#!/usr/bin/env bash
# Kubernetes pods that start: the graspd Deployment rendered from deploy/k8s
# (kubectl kustomize) run by `podman kube play` with the image built by
# deploy/build-image.sh. Checks that the pod runs as the manifest's non-root
# user with its security context (read-only root, no capabilities, no new
# privileges, seccomp), that the manifest's gRPC startup and readiness probes
# pass (run from the host the way the kubelet runs them), that graspctl solves
# the paper's case through the pod's port, and that `podman kube down` drains:
# a long StreamIterations call in flight completes. Then the proxy's
# Kubernetes config (the rendered ConfigMap graspd-haproxy) in its image over
# three graspd containers it finds by DNS, as behind the headless Service
# (tests/k8s/proxy_over_dns.py): affinity, and a replica lost.
#
# Usage (root, Debian 12): bash tests/k8s/kube_play_test.sh [build-dir]
#   build-dir holds the host's graspctl (default: build; built if missing).
#   GRASPD_SKIP_IMAGE_BUILD=1 reuses an image already built.
set -euo pipefail
cd "$(dirname "$0")/../.."
BUILD="${1:-build}"
export CONTAINERS_CONF="${CONTAINERS_CONF:-$PWD/deploy/container/containers.conf}"
PY=/usr/bin/python3
WORK="$(mktemp -d)"
KUBE="$WORK/graspd-deployment.yaml"
passed=0
failed=0

NET="graspd-kube-dns-$$"
DNS_CONTAINERS=()
cleanup() {
  if [ -s "$KUBE" ]; then podman kube down "$KUBE" > /dev/null 2>&1 || true; fi
  for c in "${DNS_CONTAINERS[@]}"; do podman rm -f "$c" > /dev/null 2>&1 || true; done
  podman network rm "$NET" > /dev/null 2>&1 || true
  if [ -n "${logs_pid:-}" ]; then kill "$logs_pid" 2> /dev/null || true; fi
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

for tool in kubectl podman; do
  command -v "$tool" > /dev/null || { echo "kube_play_test.sh: '$tool' is not installed" >&2; exit 1; }
done
if [ "${GRASPD_SKIP_IMAGE_BUILD:-0}" != 1 ]; then
  bash deploy/build-image.sh
fi
GRASPCTL="$BUILD/client/graspctl/graspctl"
if [ ! -x "$GRASPCTL" ] || [ ! -d "$BUILD/python/graspclient" ]; then
  cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release > /dev/null
  cmake --build "$BUILD" -j2 --target graspctl graspclient
fi

free_port() { $PY -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

# Render deploy/k8s and keep what podman kube play runs: the graspd
# Deployment (Services, the HPA and the PDB need a cluster; the proxy's
# Deployment needs the cluster's DNS). Two changes, both for running it on
# one host: podman 4.3 publishes every containerPort on the host (hostPort
# defaults to containerPort), so each port gets a free loopback host port
# instead of the same port on every interface, and one replica (the others
# would want the same host ports).
kubectl kustomize deploy/k8s > "$WORK/rendered.yaml"
GRPC_HOST_PORT="$(free_port)"
METRICS_HOST_PORT="$(free_port)"
$PY - "$WORK/rendered.yaml" "$KUBE" "$WORK/probes.env" "$GRPC_HOST_PORT" "$METRICS_HOST_PORT" <<'PYEOF'
import sys, yaml
docs = [d for d in yaml.safe_load_all(open(sys.argv[1])) if d]
(dep,) = [d for d in docs if d["kind"] == "Deployment" and d["metadata"]["name"] == "graspd"]
pod = dep["spec"]["template"]["spec"]
(c,) = pod["containers"]
ports = {p["name"]: p["containerPort"] for p in c["ports"]}
host_ports = {"grpc": int(sys.argv[4]), "metrics": int(sys.argv[5])}
assert set(ports) == set(host_ports), ports
dep["spec"]["replicas"] = 1
for p in c["ports"]:
    p["hostIP"], p["hostPort"] = "127.0.0.1", host_ports[p["name"]]
yaml.safe_dump(dep, open(sys.argv[2], "w"), sort_keys=False)
env = {e["name"]: e.get("value", "") for e in c.get("env", [])}
with open(sys.argv[3], "w") as out:
    for probe in ("startupProbe", "readinessProbe"):
        p = c[probe]
        port = p["grpc"]["port"]
        port = host_ports[next(n for n, v in ports.items() if port in (n, v))]
        out.write(f"{probe}_port={port}\n{probe}_period={p.get('periodSeconds', 10)}\n"
                  f"{probe}_failures={p.get('failureThreshold', 3)}\n"
                  f"{probe}_timeout={p.get('timeoutSeconds', 1)}\n")
    sc = pod["securityContext"]
    out.write(f"run_as_user={sc['runAsUser']}\nrun_as_group={sc['runAsGroup']}\n"
              f"run_as_non_root={str(sc['runAsNonRoot']).lower()}\n"
              f"read_only_root={str(c['securityContext']['readOnlyRootFilesystem']).lower()}\n"
              f"grace={pod['terminationGracePeriodSeconds']}\n"
              f"drain_timeout={env['GRASPD_DRAIN_TIMEOUT']}\n"
              f"container={c['name']}\n")
PYEOF
# shellcheck disable=SC1091
. "$WORK/probes.env"

podman kube down "$KUBE" > /dev/null 2>&1 || true  # a run interrupted before
podman kube play "$KUBE" > "$WORK/play.log" 2>&1 || { cat "$WORK/play.log"; exit 1; }
POD="$(podman pod ps --filter label=app.kubernetes.io/name=graspd --format '{{.Name}}' | head -n 1)"
if [ -z "$POD" ]; then
  POD="$(podman pod ps --format '{{.Name}}' | grep '^graspd' | head -n 1)"
fi
CTR="$(podman ps --filter "pod=$POD" --format '{{.Names}}' | grep -- "-$container\$" | head -n 1)"
echo "pod $POD, container $CTR"
podman logs -f "$CTR" > "$WORK/graspd.log" 2>&1 &
logs_pid=$!
ADDR="127.0.0.1:$GRPC_HOST_PORT"
echo "the pod's gRPC port: $ADDR"

probe() {  # probe NAME: the manifest's gRPC probe as the kubelet runs it
  local name="$1" period failures timeout port
  period="$(eval echo "\$${name}_period")"
  failures="$(eval echo "\$${name}_failures")"
  timeout="$(eval echo "\$${name}_timeout")"
  port="$(eval echo "\$${name}_port")"
  local n
  for n in $(seq "$failures"); do
    if "$GRASPCTL" health --server "127.0.0.1:$port" --timeout "$timeout" > /dev/null 2>&1; then
      echo "  $name passed at attempt $n (period ${period} s)"
      return 0
    fi
    sleep "$period"
  done
  return 1
}
check "the pod's startup probe (gRPC health, ${startupProbe_failures} x ${startupProbe_period} s) passes" probe startupProbe
check "the pod's readiness probe (gRPC health on :$readinessProbe_port) passes" probe readinessProbe

in_pod() { podman exec "$CTR" "$@"; }
status_field() { in_pod grep "^$1:" /proc/self/status | awk '{print $2}'; }
check "the container runs as the manifest's user $run_as_user (runAsNonRoot: $run_as_non_root)" \
  test "$(in_pod id -u)" = "$run_as_user" -a "$(in_pod id -u)" != 0
check "... and group $run_as_group" test "$(in_pod id -g)" = "$run_as_group"
check "the root filesystem is read-only (readOnlyRootFilesystem: $read_only_root)" \
  test "$(podman inspect "$CTR" --format '{{.HostConfig.ReadonlyRootfs}}')" = "$read_only_root"
read_only() { ! in_pod sh -c 'echo x > /usr/local/bin/probe' 2> /dev/null; }
check "... and writing to it fails" read_only
check "no capabilities (capabilities.drop: [ALL])" test "$(status_field CapEff)" = 0000000000000000
check "no privilege escalation (allowPrivilegeEscalation: false)" test "$(status_field NoNewPrivs)" = 1
check "a seccomp filter (seccompProfile: RuntimeDefault)" test "$(status_field Seccomp)" = 2

# The paper's case through the pod's port, equal to graspctl --local.
REQUEST=tests/data/paper_gravity_margin0.json
"$GRASPCTL" solve --server "$ADDR" --request "$REQUEST" --json > "$WORK/remote.json" || true
"$GRASPCTL" solve --local --request "$REQUEST" --json > "$WORK/local.json"
same_answer() {
  $PY - "$WORK/remote.json" "$WORK/local.json" <<'PYEOF'
import json, sys
remote, local = (json.load(open(p)) for p in sys.argv[1:3])
assert remote["status"] == "OPTIMAL", remote.get("status")
assert len(remote["forces"]) == len(local["forces"]) == 4
for a, b in zip(remote["forces"], local["forces"]):
    for key in ("tangent", "bitangent", "normal", "torsion"):
        assert abs(a.get(key, 0) - b.get(key, 0)) <= 1e-9 * (1 + abs(b.get(key, 0))), (key, a, b)
PYEOF
}
check "graspctl solve --server $ADDR: the paper's case, OPTIMAL, equal to graspctl --local" same_answer

# Down during a long call (a 10^6-step flow streamed every 3rd step, ~2 s
# outside a container): the call completes, graspd drains and exits 0. podman 4.3's
# `kube down` alone kills the containers at once (SIGKILL, no grace; fixed in
# podman 5.1), and podman ignores terminationGracePeriodSeconds and runs no
# preStop hooks. So down is what the kubelet does on deletion after preStop
# (SIGTERM to the pod's containers, then up to terminationGracePeriodSeconds;
# the pod's sandbox, holding its network, stays until they have exited),
# `podman stop -t` of the graspd container, and then `podman kube down`.
$PY - "$REQUEST" "$WORK/long.json" <<'PYEOF'
import json, sys
r = json.load(open(sys.argv[1]))
# A floor keeps the flow inside the cones: its ending is an answer.
r["options"] = {"method": "GRADIENT_FLOW", "maxIterations": 1000000, "coldStart": True,
                "traceEvery": 3, "marginFloor": 0.0}
json.dump(r, open(sys.argv[2], "w"))
PYEOF
"$GRASPCTL" stream --server "$ADDR" --request "$WORK/long.json" --timeout 120 \
  > "$WORK/long-answer.txt" 2> "$WORK/long-error.txt" &
long_call=$!
for _ in $(seq 200); do  # until the call streams (admitted, running)
  [ -s "$WORK/long-answer.txt" ] && break
  sleep 0.05
done
down_rc=0
podman stop -t "$grace" "$CTR" > "$WORK/down.log" 2>&1 || down_rc=$?
exit_code="$(podman inspect "$CTR" --format '{{.State.ExitCode}}' 2>&1)"
podman kube down "$KUBE" >> "$WORK/down.log" 2>&1 || down_rc=$?
long_rc=0
wait "$long_call" || long_rc=$?
completed() { test "$long_rc" = 0 && grep -q '^status: ' "$WORK/long-answer.txt"; }
check "stop -t $grace + kube down (exit $down_rc) let the call in flight complete (graspctl exit $long_rc)" completed
check "graspd exited 0 (drained, not killed)" test "$exit_code" = 0
[ "$long_rc" = 0 ] || cat "$WORK/long-error.txt"
wait "$logs_pid" 2> /dev/null || true
logs_pid=""
check "graspd logged the drain with the call in flight" grep -q 'draining (1 in flight' "$WORK/graspd.log"
check "graspd logged 'drained; exiting'" grep -q 'drained; exiting' "$WORK/graspd.log"
check "kube down removed the pod" test -z "$(podman pod ps --filter "name=^$POD\$" --format '{{.Name}}')"

# The proxy's Kubernetes config over replicas found by DNS. podman's DNS
# answers a network alias with the address of every container holding it,
# as the cluster DNS answers a headless Service's name with its ready pods.
$PY - "$WORK/rendered.yaml" "$WORK/haproxy.cfg" "$WORK/proxy.env" <<'PYEOF'
import sys, yaml
docs = [d for d in yaml.safe_load_all(open(sys.argv[1])) if d]
(cm,) = [d for d in docs if d["kind"] == "ConfigMap" and d["metadata"]["name"].startswith("graspd-haproxy")]
open(sys.argv[2], "w").write(cm["data"]["haproxy.cfg"])
(dep,) = [d for d in docs if d["kind"] == "Deployment" and d["metadata"]["name"] == "graspd-haproxy"]
(c,) = dep["spec"]["template"]["spec"]["containers"]
(template,) = [l.split() for l in cm["data"]["haproxy.cfg"].splitlines()
               if l.strip().startswith("server-template ")]
host = template[3].strip('"').rsplit(":", 1)[0]
ports = {p["name"]: p["containerPort"] for p in c["ports"]}
with open(sys.argv[3], "w") as out:
    out.write(f"proxy_image={c['image']}\nreplicas_name={host.replace('${POD_NAMESPACE}', 'default').replace('${CLUSTER_DOMAIN-cluster.local}', 'cluster.local')}\n"
              f"proxy_grpc_port={ports['grpc']}\nproxy_stats_port={ports['stats']}\n"
              f"proxy_user={dep['spec']['template']['spec']['securityContext']['runAsUser']}\n")
PYEOF
# shellcheck disable=SC1091
. "$WORK/proxy.env"
echo "replicas found as $replicas_name"
podman network create "$NET" > /dev/null
for n in 1 2 3; do
  DNS_CONTAINERS+=("graspd-kube-dns-$$-$n")
  podman run -d --name "graspd-kube-dns-$$-$n" --network "$NET" --network-alias "$replicas_name" \
    localhost/graspd:latest > /dev/null
done
PROXY_PORT="$(free_port)"
STATS_PORT="$(free_port)"
DNS_CONTAINERS+=("graspd-kube-dns-$$-proxy")
podman run -d --name "graspd-kube-dns-$$-proxy" --network "$NET" -e POD_NAMESPACE=default \
  --user "$proxy_user:$proxy_user" --read-only --tmpfs /tmp --cap-drop all \
  -v "$WORK/haproxy.cfg:/etc/haproxy/haproxy.cfg:ro" \
  -p "127.0.0.1:$PROXY_PORT:$proxy_grpc_port" -p "127.0.0.1:$STATS_PORT:$proxy_stats_port" \
  "$proxy_image" > /dev/null
chmod a+r "$WORK/haproxy.cfg"
over_dns() {
  PYTHONPATH="$BUILD/python" $PY tests/k8s/proxy_over_dns.py "127.0.0.1:$PROXY_PORT" \
    "http://127.0.0.1:$STATS_PORT/stats" "${DNS_CONTAINERS[@]:0:3}" | tee "$WORK/over-dns.txt"
  test "${PIPESTATUS[0]}" = 0
}
check "the proxy's Kubernetes config over three replicas found by DNS (details above)" over_dns
podman logs "graspd-kube-dns-$$-proxy" > "$WORK/proxy.log" 2>&1 || true
grep -q 'FAIL' "$WORK/over-dns.txt" && tail -n 20 "$WORK/proxy.log"

echo "$passed passed, $failed failed"
test "$failed" = 0
