"""deploy/k8s: the manifests render (kubectl kustomize, offline) and hang together.

`kubectl apply --dry-run=client` needs an API server for discovery, so the
checks below are the schema facts these manifests rely on, and the links
between objects (selectors, named ports, probe ports, drain timing).
"""

import os
import shutil
import subprocess

import pytest
import yaml

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
K8S = os.path.join(ROOT, "deploy", "k8s")


def _render():
    kubectl = shutil.which("kubectl")
    if kubectl:
        out = subprocess.run([kubectl, "kustomize", K8S], check=True, capture_output=True,
                             text=True).stdout
        # kustomize's configMapGenerator appends a content hash to the name.
        return [d for d in yaml.safe_load_all(out) if d]
    kustomization = yaml.safe_load(open(os.path.join(K8S, "kustomization.yaml")))
    docs = []
    for resource in kustomization["resources"]:
        docs += [d for d in yaml.safe_load_all(open(os.path.join(K8S, resource))) if d]
    for gen in kustomization["configMapGenerator"]:
        data = {}
        for entry in gen["files"]:
            key, path = entry.split("=", 1)
            data[key] = open(os.path.join(K8S, path)).read()
        docs.append({"apiVersion": "v1", "kind": "ConfigMap",
                     "metadata": {"name": gen["name"]}, "data": data})
    return docs


@pytest.fixture(scope="module")
def objects():
    docs = _render()
    by_kind = {}
    for d in docs:
        assert {"apiVersion", "kind", "metadata"} <= d.keys(), d
        assert d["metadata"].get("name"), d
        by_kind.setdefault(d["kind"], {})[d["metadata"]["name"]] = d
    return by_kind


def _matches(selector, labels):
    return all(labels.get(k) == v for k, v in selector.items())


def _env(container):
    return {e["name"]: e["value"] for e in container.get("env", [])}


def test_every_file_is_in_the_kustomization_or_documented():
    kustomization = yaml.safe_load(open(os.path.join(K8S, "kustomization.yaml")))
    listed = set(kustomization["resources"]) | {"kustomization.yaml", "haproxy/haproxy.cfg"}
    # podmonitor.yaml needs the Prometheus Operator's CRD: opt-in.
    listed.add("podmonitor.yaml")
    for folder, _, files in os.walk(K8S):
        for f in files:
            rel = os.path.relpath(os.path.join(folder, f), K8S)
            assert rel in listed, f"{rel} is neither a resource nor documented"


def test_deployment_runs_graspd_on_two_cores_with_grpc_probes(objects):
    dep = objects["Deployment"]["graspd"]
    assert dep["apiVersion"] == "apps/v1"
    pod = dep["spec"]["template"]
    assert _matches(dep["spec"]["selector"]["matchLabels"], pod["metadata"]["labels"])
    (c,) = pod["spec"]["containers"]
    ports = {p["name"]: p["containerPort"] for p in c["ports"]}
    assert ports == {"grpc": 50051, "metrics": 9464}
    env = _env(c)
    assert env["GRASPD_LISTEN"].endswith(":50051") and env["GRASPD_LISTEN"].startswith("0.0.0.0")
    assert env["GRASPD_METRICS_LISTEN"] == "0.0.0.0:9464"
    assert c["resources"]["limits"]["cpu"] == "2" and c["resources"]["requests"]["cpu"] == "2"
    assert env["GRASPD_WORKERS"] == "2"  # one solver thread per core of the limit
    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
        assert c[probe]["grpc"]["port"] == 50051, probe
    assert pod["spec"]["securityContext"]["runAsNonRoot"] is True
    assert pod["spec"]["securityContext"]["runAsUser"] == 10001  # the image's user


def test_termination_grace_covers_prestop_and_drain(objects):
    pod = objects["Deployment"]["graspd"]["spec"]["template"]["spec"]
    (c,) = pod["containers"]
    command = c["lifecycle"]["preStop"]["exec"]["command"]
    assert command[0] == "/bin/sleep"
    pre_stop = float(command[1])
    drain = float(_env(c)["GRASPD_DRAIN_TIMEOUT"])
    exit_allowance = 2.0  # graspd exits 1-2 s after "drained" (docs)
    assert pod["terminationGracePeriodSeconds"] >= pre_stop + drain + exit_allowance
    # Readiness must notice NOT_SERVING well within the drain.
    assert c["readinessProbe"]["periodSeconds"] * c["readinessProbe"]["failureThreshold"] < drain


def test_services_select_the_pods_and_name_their_ports(objects):
    pod = objects["Deployment"]["graspd"]["spec"]["template"]
    names = {p["name"] for p in pod["spec"]["containers"][0]["ports"]}
    for name in ("graspd", "graspd-replicas"):
        svc = objects["Service"][name]
        assert _matches(svc["spec"]["selector"], pod["metadata"]["labels"])
        for port in svc["spec"]["ports"]:
            assert port["targetPort"] in names
    assert objects["Service"]["graspd-replicas"]["spec"]["clusterIP"] == "None"


def test_scrape_annotations_point_at_the_metrics_port(objects):
    pod = objects["Deployment"]["graspd"]["spec"]["template"]
    ann = pod["metadata"]["annotations"]
    assert ann["prometheus.io/scrape"] == "true"
    assert ann["prometheus.io/path"] == "/metrics"
    ports = {p["name"]: p["containerPort"] for p in pod["spec"]["containers"][0]["ports"]}
    assert int(ann["prometheus.io/port"]) == ports["metrics"]
    monitor = yaml.safe_load(open(os.path.join(K8S, "podmonitor.yaml")))
    assert monitor["kind"] == "PodMonitor"
    assert _matches(monitor["spec"]["selector"]["matchLabels"], pod["metadata"]["labels"])
    assert monitor["spec"]["podMetricsEndpoints"][0]["port"] == "metrics"


def test_hpa_and_pdb_target_graspd(objects):
    hpa = objects["HorizontalPodAutoscaler"]["graspd"]
    assert hpa["apiVersion"] == "autoscaling/v2"
    assert hpa["spec"]["scaleTargetRef"] == {"apiVersion": "apps/v1", "kind": "Deployment",
                                             "name": "graspd"}
    assert 1 <= hpa["spec"]["minReplicas"] <= hpa["spec"]["maxReplicas"]
    (metric,) = hpa["spec"]["metrics"]
    assert metric["resource"]["name"] == "cpu"
    pdb = objects["PodDisruptionBudget"]["graspd"]
    assert pdb["apiVersion"] == "policy/v1"
    pod = objects["Deployment"]["graspd"]["spec"]["template"]
    assert _matches(pdb["spec"]["selector"]["matchLabels"], pod["metadata"]["labels"])
    # A PDB that allows no disruption would block node drains for ever.
    assert pdb["spec"].get("maxUnavailable", 0) >= 1 or \
        pdb["spec"]["minAvailable"] < hpa["spec"]["minReplicas"]


def _routing(config):
    """The directives between the lines `# @routing-begin` and `# @routing-end`
    of a HAProxy config (comments left out)."""
    lines = [line.strip() for line in config.splitlines()]
    begin = next(n for n, line in enumerate(lines) if line.startswith("# @routing-begin"))
    end = lines.index("# @routing-end")
    return [line for line in lines[begin + 1:end] if line and not line.startswith("#")]


def _haproxy_config(objects):
    (cm,) = [c for n, c in objects["ConfigMap"].items() if n.startswith("graspd-haproxy")]
    return cm, cm["data"]["haproxy.cfg"]


def test_haproxy_routes_like_the_tested_config(objects):
    """The Kubernetes proxy has the routing rules tests/proxy runs with real
    replicas (deploy/haproxy/haproxy.cfg), line for line."""
    _, config = _haproxy_config(objects)
    tested = open(os.path.join(ROOT, "deploy", "haproxy", "haproxy.cfg")).read()
    assert _routing(config) == _routing(tested)
    rules = _routing(config)
    assert "balance hdr(x-grasp-id)" in rules and "hash-type consistent" in rules
    default_server = next(r.split() for r in rules if r.startswith("default-server "))
    assert default_server[default_server.index("proto") + 1] == "h2"  # HTTP/2 to graspd
    assert "check" in default_server and "resolvers" in default_server
    # The health check asks grpc.health.v1.Health/Check and wants SERVING.
    sent = bytes.fromhex("".join(r.split()[-1] for r in rules
                                 if r.startswith("tcp-check send-binary")))
    assert sent.startswith(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n")
    assert b"/grpc.health.v1.Health/Check" in sent and b"application/grpc" in sent
    assert sent.endswith(bytes.fromhex("000005" "00" "01" "00000001" "0000000000"))
    # The last rule decides: the answer's DATA frame, HealthCheckResponse{status: SERVING}.
    last = [r for r in rules if r.startswith("tcp-check expect")][-1].split()
    assert last[-2] == "binary" and last[-1] == "000007" "00" "00" "00000001" "0000000002" "0801"


def test_haproxy_finds_the_replicas_through_the_headless_service(objects):
    cm, config = _haproxy_config(objects)
    (template,) = [line.split() for line in config.splitlines()
                   if line.strip().startswith("server-template ")]
    host, port = template[3].strip('"').rsplit(":", 1)
    assert host.startswith("graspd-replicas.${POD_NAMESPACE}.svc.")
    replicas = objects["Service"]["graspd-replicas"]
    assert replicas["spec"]["clusterIP"] == "None"
    assert int(port) == replicas["spec"]["ports"][0]["port"] == 50051
    # As many slots as the autoscaler may make replicas.
    assert int(template[2]) >= objects["HorizontalPodAutoscaler"]["graspd"]["spec"]["maxReplicas"]

    dep = objects["Deployment"]["graspd-haproxy"]
    pod = dep["spec"]["template"]
    (c,) = pod["spec"]["containers"]
    assert c["args"] == ["-f", "/etc/haproxy/haproxy.cfg"]
    volumes = {v["name"]: v for v in pod["spec"]["volumes"]}
    mounts = {m["mountPath"]: m["name"] for m in c["volumeMounts"]}
    # The generated ConfigMap (name with kustomize's hash) holds haproxy.cfg.
    assert volumes[mounts["/etc/haproxy"]]["configMap"]["name"] == cm["metadata"]["name"]
    assert "emptyDir" in volumes[mounts["/tmp"]]  # the runtime socket, read-only root
    env = {e["name"]: e for e in c["env"]}
    assert env["POD_NAMESPACE"]["valueFrom"]["fieldRef"]["fieldPath"] == "metadata.namespace"
    ports = {p["name"]: p["containerPort"] for p in c["ports"]}
    assert f"bind :{ports['grpc']} proto h2" in config
    assert f"bind :{ports['stats']}" in config
    assert c["readinessProbe"]["httpGet"]["port"] == "stats"
    assert f"monitor-uri {c['readinessProbe']['httpGet']['path']}" in config
    assert pod["metadata"]["annotations"]["prometheus.io/port"] == str(ports["stats"])
    assert pod["spec"]["securityContext"]["runAsNonRoot"] is True
    # hard-stop-after bounds the proxy's drain; the grace period covers it.
    hard_stop = next(int(line.split()[1].rstrip("s")) for line in config.splitlines()
                     if line.strip().startswith("hard-stop-after"))
    pre_stop = float(c["lifecycle"]["preStop"]["exec"]["command"][1])
    assert pod["spec"]["terminationGracePeriodSeconds"] >= pre_stop + hard_stop

    svc = objects["Service"]["graspd-affinity"]
    assert _matches(svc["spec"]["selector"], pod["metadata"]["labels"])
    assert svc["spec"]["ports"][0]["targetPort"] in ports


def test_haproxy_accepts_both_configs(objects, tmp_path):
    """haproxy -c on the rendered Kubernetes config and on deploy/haproxy's."""
    haproxy = shutil.which("haproxy") or "/usr/sbin/haproxy"
    if not os.path.exists(haproxy):
        pytest.skip("haproxy is not installed")
    _, config = _haproxy_config(objects)
    rendered = tmp_path / "haproxy.cfg"
    rendered.write_text(config)
    env = dict(os.environ, POD_NAMESPACE="default",
               HAPROXY_STATS_SOCKET=str(tmp_path / "haproxy.sock"))
    for path in (str(rendered), os.path.join(ROOT, "deploy", "haproxy", "haproxy.cfg")):
        out = subprocess.run([haproxy, "-c", "-f", path], env=env, capture_output=True,
                             text=True)
        assert out.returncode == 0, out.stdout + out.stderr


def test_graspd_understands_every_variable_the_manifests_set():
    """Each GRASPD_* in the manifests is a documented graspd variable."""
    binary = os.environ.get("GRASPD_BINARY")
    if not binary or not os.path.exists(binary):
        pytest.skip("GRASPD_BINARY is not set")
    usage = subprocess.run([binary, "--help"], capture_output=True, text=True).stdout
    dep = yaml.safe_load(open(os.path.join(K8S, "deployment.yaml")))
    for name in _env(dep["spec"]["template"]["spec"]["containers"][0]):
        assert f"[{name}]" in usage, name
