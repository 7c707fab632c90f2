"""Planner trajectories through an affinity proxy, shared by tests/proxy and
tests/k8s: many grasp ids, each called again and again with a wrench that
turns a little from call to call, every call carrying x-grasp-id; the proxy
names the replica that answered in the header x-graspd-replica."""

import math
import os
import urllib.request

import numpy as np
from google.protobuf import json_format

from graspclient._proto import pb

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
CASE = os.path.join(ROOT, "tests", "data", "paper_gravity_margin20.json")


def wrench(step, i):
    """Gravity on the paper's object plus a small side force turning with the step."""
    angle = 0.15 * step + 0.4 * i
    return (0.8 * math.cos(angle), 0.8 * math.sin(angle), -10.0)


def request(grasp_id, step, i, cold=False):
    """The paper's grasp (tests/data/paper_gravity_margin20.json) for id and step."""
    with open(CASE) as f:
        r = json_format.Parse(f.read(), pb.SolveRequest())
    r.grasp.id = grasp_id
    r.wrench.force.x, r.wrench.force.y, r.wrench.force.z = wrench(step, i)
    r.options.cold_start = cold
    return r


def forces(response):
    return np.array([[f.tangent, f.bitangent, f.normal, f.torsion] for f in response.forces])


def solve_via_proxy(stub, grasp_id, step, i, timeout=60):
    """(replica that answered, SolveResponse) of one call through the proxy."""
    response, call = stub.Solve.with_call(request(grasp_id, step, i),
                                          metadata=[("x-grasp-id", grasp_id)], timeout=timeout)
    replica = dict(call.initial_metadata()).get("x-graspd-replica")
    assert replica, f"{grasp_id}: no x-graspd-replica header from the proxy"
    return replica, response


def same_as_cold(ours, cold, what):
    """An answer equals the cold solve of the same request."""
    assert not cold.warm_started, what
    assert ours.status == pb.OPTIMAL == cold.status, (what, ours.message)
    expected = forces(cold)
    np.testing.assert_allclose(forces(ours), expected, rtol=0,
                               atol=1e-6 * np.abs(expected).max(), err_msg=what)
    assert abs(ours.cost - cold.cost) <= 1e-8 * abs(cold.cost) + 1e-12, what


def stats_csv(url):
    """HAProxy's stats page as CSV rows (url: http://host:port/stats)."""
    import csv
    import io
    with urllib.request.urlopen(url + ";csv", timeout=10) as r:
        text = r.read().decode().lstrip("# ")
    return list(csv.DictReader(io.StringIO(text)))
