"""The Kubernetes proxy config (deploy/k8s/haproxy/haproxy.cfg, rendered) over
graspd replicas it finds by DNS, as behind the headless Service.

Run by tests/k8s/kube_play_test.sh, which starts the graspd containers on one
podman network, each with the network alias the config asks for
(graspd-replicas.<namespace>.svc.cluster.local: podman's DNS then answers it
with every replica's address, as the cluster DNS does for a headless
Service), and the proxy's container with the rendered config.

Usage: proxy_over_dns.py PROXY_ADDR STATS_URL CONTAINER...
Prints one line per check (PASS/FAIL) and exits 1 on a failure.
"""

import collections
import os
import subprocess
import sys
import time

import grpc

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "proxy"))
from planner import request, same_as_cold, solve_via_proxy, stats_csv  # noqa: E402

from graspclient._proto import pb_grpc  # noqa: E402

IDS = [f"cell-{i:02d}" for i in range(30)]


def slots(stats_url):
    """{slot: (status, check_status, address)} of backend graspd."""
    return {r["svname"]: (r["status"], r["check_status"], r["addr"])
            for r in stats_csv(stats_url)
            if r["pxname"] == "graspd" and r["svname"] not in ("FRONTEND", "BACKEND")}


def wait_for(stats_url, predicate, what, timeout=90):
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        try:
            last = slots(stats_url)
            if predicate(last):
                return last
        except OSError:
            pass  # not listening yet
        time.sleep(0.2)
    raise AssertionError(f"{what}: not within {timeout} s; last {last}")


def main(proxy, stats_url, containers):
    results = []

    def check(what, ok):
        print(("PASS " if ok else "FAIL ") + what, flush=True)
        results.append(bool(ok))

    # A slot whose address just resolved shows UP before its first health
    # check has run (check status INI): wait for the checks themselves.
    up = wait_for(stats_url,
                  lambda s: sum(v[0] == "UP" and v[1] == "L7OK" for v in s.values())
                  == len(containers),
                  f"{len(containers)} replicas UP by their health checks")
    live = {n: v for n, v in up.items() if v[0] == "UP"}
    check(f"the proxy found the {len(containers)} replicas by DNS, each UP by the gRPC health "
          f"check: {sorted((n, v[1]) for n, v in live.items())}",
          all(v[1] == "L7OK" for v in live.values()))
    check(f"the other {len(up) - len(live)} server-template slots wait for more replicas "
          "(no address yet)", all(v[0].startswith("MAINT") for n, v in up.items() if n not in live))

    channel = grpc.insecure_channel(proxy)
    stub = pb_grpc.GraspForceOptimizerStub(channel)
    home, calls = {}, []
    for step in range(3):
        for i, grasp_id in enumerate(IDS):
            replica, response = solve_via_proxy(stub, grasp_id, step, i)
            calls.append((step, grasp_id, replica, response.warm_started))
            home.setdefault(grasp_id, replica)
    check("each id's calls land on one replica", all(home[c[1]] == c[2] for c in calls))
    check("... warm-started from its second call on",
          all(c[3] == (c[0] > 0) for c in calls))
    held = collections.Counter(home.values())
    check(f"the ids spread over all replicas {dict(sorted(held.items()))}",
          len(held) == len(containers))

    # A replica lost: its container is killed and leaves the DNS answer.
    lost = containers[1]
    subprocess.run(["podman", "kill", lost], check=True, capture_output=True)
    after = wait_for(stats_url, lambda s: sum(v[0] == "UP" for v in s.values()) == len(live) - 1,
                     f"{lost} out")
    (lost_slot,) = [n for n in live if after[n][0] != "UP"]
    check(f"killed {lost}: the proxy takes its slot {lost_slot} out ({after[lost_slot][0]}, "
          f"{after[lost_slot][1]}), the other slots stay UP", lost_slot in held)
    moved = {i for i in IDS if home[i] == lost_slot}
    new_home, cold, mismatches = {}, collections.Counter(), []
    for step in range(3, 6):
        for i, grasp_id in enumerate(IDS):
            replica, response = solve_via_proxy(stub, grasp_id, step, i)
            calls.append((step, grasp_id, replica, response.warm_started))
            if grasp_id in moved:
                new_home.setdefault(grasp_id, replica)
                if replica != new_home[grasp_id]:
                    cold["(moved twice)"] += 1
                if not response.warm_started:
                    cold[grasp_id] += 1
            elif replica != home[grasp_id] or not response.warm_started:
                cold["(others)"] += 1
            # The same request solved cold (no id: any replica).
            reference = stub.Solve(request("", step, i, cold=True), timeout=60)
            try:
                same_as_cold(response, reference, f"{grasp_id} at step {step}")
            except AssertionError as e:
                mismatches.append(str(e))
    check(f"only its {len(moved)} ids moved, each cold once, then warm on its new replica",
          set(cold) == moved and set(cold.values()) == {1})
    check(f"every answer after the loss equals a cold solve ({len(mismatches)} differ)",
          not mismatches)
    for m in mismatches[:3]:
        print(m)
    channel.close()
    return all(results)


if __name__ == "__main__":
    sys.exit(0 if main(sys.argv[1], sys.argv[2], sys.argv[3:]) else 1)
