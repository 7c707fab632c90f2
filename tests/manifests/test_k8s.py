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
    listed = set(kustomization["resources"]) | {"kustomization.yaml", "envoy/envoy.yaml"}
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


def test_envoy_hashes_the_grasp_id_onto_the_replicas(objects):
    configmaps = [c for n, c in objects["ConfigMap"].items() if n.startswith("graspd-envoy")]
    (cm,) = configmaps
    config = yaml.safe_load(cm["data"]["envoy.yaml"])
    (cluster,) = config["static_resources"]["clusters"]
    assert cluster["lb_policy"] == "RING_HASH"
    assert cluster["type"] == "STRICT_DNS"
    address = cluster["load_assignment"]["endpoints"][0]["lb_endpoints"][0]["endpoint"][
        "address"]["socket_address"]
    assert address["address"] == "graspd-replicas" and address["port_value"] == 50051
    assert "grpc_health_check" in cluster["health_checks"][0]
    assert "http2_protocol_options" in cluster["typed_extension_protocol_options"][
        "envoy.extensions.upstreams.http.v3.HttpProtocolOptions"]["explicit_http_config"]
    (listener,) = config["static_resources"]["listeners"]
    hcm = listener["filter_chains"][0]["filters"][0]["typed_config"]
    routes = hcm["route_config"]["virtual_hosts"][0]["routes"]
    grasp_route = next(r for r in routes if r["match"].get("prefix") == "/grasp.v1.GraspForceOptimizer/")
    assert grasp_route["route"]["hash_policy"] == [{"header": {"header_name": "x-grasp-id"}}]
    assert grasp_route["route"]["cluster"] == cluster["name"]
    # The Envoy pods mount the generated ConfigMap (name with kustomize's hash).
    envoy = objects["Deployment"]["graspd-envoy"]["spec"]["template"]["spec"]
    assert envoy["volumes"][0]["configMap"]["name"] == cm["metadata"]["name"]
    assert envoy["containers"][0]["args"] == ["-c", "/etc/envoy/envoy.yaml"]
    svc = objects["Service"]["graspd-affinity"]
    assert _matches(svc["spec"]["selector"],
                    objects["Deployment"]["graspd-envoy"]["spec"]["template"]["metadata"]["labels"])


def test_graspd_understands_every_variable_the_manifests_set():
    """Each GRASPD_* in the manifests is a documented graspd variable."""
    binary = os.environ.get("GRASPD_BINARY")
    if not binary or not os.path.exists(binary):
        pytest.skip("GRASPD_BINARY is not set")
    usage = subprocess.run([binary, "--help"], capture_output=True, text=True).stdout
    dep = yaml.safe_load(open(os.path.join(K8S, "deployment.yaml")))
    for name in _env(dep["spec"]["template"]["spec"]["containers"][0]):
        assert f"[{name}]" in usage, name
