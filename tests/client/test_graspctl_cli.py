"""graspctl's command line: --help per command, --cold-start, and
solve --requests FILE.jsonl (SolveBatch; the core with --local), against the
real binary and a real graspd."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "support"))
from graspd_process import binary, running_graspd  # noqa: E402

DATA = os.path.join(HERE, "..", "data")
CASES = ["paper_gravity_margin0.json", "paper_gravity_margin20.json", "paper_wrench_margin20.json"]
COMMANDS = ["solve", "stream", "watch", "health", "bench"]
# The commands that send a request, and so take --cold-start.
REQUEST_COMMANDS = ["solve", "stream", "bench"]


@pytest.fixture(scope="module")
def graspctl():
    return binary("GRASPCTL_BINARY")


@pytest.fixture(scope="module")
def graspd():
    with running_graspd() as server:
        yield server


def run(graspctl, *args, stdin=None):
    return subprocess.run([graspctl, *args], capture_output=True, text=True, input=stdin,
                          timeout=120)


def case(name):
    with open(os.path.join(DATA, name)) as f:
        return json.load(f)


def jsonl(tmp_path, requests, name="requests.jsonl"):
    path = tmp_path / name
    path.write_text("".join(json.dumps(r) + "\n" for r in requests))
    return str(path)


def forces(response):
    return np.array([[f.get(k, 0.0) for k in ("tangent", "bitangent", "normal", "torsion")]
                     for f in response.get("forces", [])]).reshape(-1, 4)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_its_help(graspctl, command):
    for flag in ("--help", "-h"):
        out = run(graspctl, command, flag)
        assert out.returncode == 0, out.stderr
        assert out.stdout.startswith(f"usage: graspctl {command} [flags]"), out.stdout
        assert f"\n  {command}  " in out.stdout
        assert ("--cold-start" in out.stdout) == (command in REQUEST_COMMANDS), out.stdout
        # watch's call has no deadline: it offers no --timeout that would do nothing.
        assert ("--timeout" in out.stdout) == (command != "watch"), out.stdout
        others = [c for c in COMMANDS if c != command]
        assert not any(f"\n  {c}  " in out.stdout for c in others), out.stdout
    assert "exit status" in run(graspctl, command, "--help").stdout


def test_help_and_unknown_commands(graspctl):
    out = run(graspctl, "--help")
    assert out.returncode == 0 and all(f"\n  {c}  " in out.stdout for c in COMMANDS)
    out = run(graspctl, "fly", "--help")
    assert out.returncode == 2 and "unknown command 'fly'" in out.stderr
    out = run(graspctl, "solve", "--bogus")
    assert out.returncode == 2 and "'graspctl solve' does not take --bogus" in out.stderr
    assert "usage: graspctl solve" in out.stderr
    # A flag of another command is unknown here.
    out = run(graspctl, "health", "--server", "127.0.0.1:1", "--cold-start")
    assert out.returncode == 2 and "--cold-start" in out.stderr
    # Named in the command line's order (it read "does not take 3 --ids 5 --rate").
    out = run(graspctl, "solve", "--local", "--rate", "5", "--ids", "3")
    assert out.returncode == 2 and "does not take --rate 5 --ids 3 (" in out.stderr, out.stderr
    out = run(graspctl, "solve", "--local", "foo bar", "baz")  # one argument with a space
    assert out.returncode == 2 and "does not take 'foo bar' baz (" in out.stderr, out.stderr
    # A missing value names the flag.
    out = run(graspctl, "solve", "--local", "--request")
    assert out.returncode == 2 and "--request" in out.stderr


def test_help_shows_the_defaults(graspctl):
    """The defaults come from the options' variables, through the parser."""
    out = run(graspctl, "bench", "--help").stdout
    assert re.search(r"--concurrency N +client threads.*\(default 4\)", out), out
    assert re.search(r"--timeout SECONDS +deadline of the call \(default 10\)", out), out
    assert "(default 1000)" in run(graspctl, "solve", "--help").stdout


def test_requests_file_locally_in_order_with_exit_codes(graspctl, tmp_path):
    requests = [case(c) for c in CASES]
    out = run(graspctl, "solve", "--local", "--requests", jsonl(tmp_path, requests))
    assert out.returncode == 0, out.stderr
    answers = [json.loads(line) for line in out.stdout.splitlines()]
    assert [a["status"] for a in answers] == ["OPTIMAL"] * 3
    assert "3 items: OPTIMAL 3" in out.stderr
    for name, answer in zip(CASES, answers):
        one = run(graspctl, "solve", "--local", "--json", "--request", os.path.join(DATA, name))
        np.testing.assert_allclose(forces(answer), forces(json.loads(one.stdout)),
                                   rtol=1e-12, atol=1e-15)
        assert answer["graspId"] == case(name)["grasp"]["id"]
    # A refused item is a line with its status; the exit code says refused.
    bad = case(CASES[0])
    bad["grasp"]["contacts"][2]["friction"] = -1
    out = run(graspctl, "solve", "--local", "--requests", "-",
              stdin=json.dumps(requests[0]) + "\n\n" + json.dumps(bad) + "\n")
    assert out.returncode == 3, out.stderr
    lines = [json.loads(line) for line in out.stdout.splitlines()]
    assert [a["status"] for a in lines] == ["OPTIMAL", "INVALID_INPUT"]
    assert "contact 2: friction" in lines[1]["message"]
    # The paper's literal flow leaves a cone: unsafe (5) outranks refused (3).
    flow = case(CASES[0])
    flow["options"].update(method="GRADIENT_FLOW", coldStart=True)
    out = run(graspctl, "solve", "--local", "--requests",
              jsonl(tmp_path, [bad, flow, requests[1]], "mixed.jsonl"))
    assert out.returncode == 5, out.stderr
    assert [json.loads(x)["status"] for x in out.stdout.splitlines()] == \
        ["INVALID_INPUT", "CONE_VIOLATED", "OPTIMAL"]


def test_bad_requests_files_are_usage_errors(graspctl, tmp_path):
    path = tmp_path / "broken.jsonl"
    path.write_text(json.dumps(case(CASES[0])) + "\n" + '{"grasp": 3}\n')
    out = run(graspctl, "solve", "--local", "--requests", str(path))
    assert out.returncode == 2 and "line 2 is not a SolveRequest" in out.stderr
    assert out.stdout == ""  # nothing solved before the whole file is read
    out = run(graspctl, "solve", "--local", "--requests", str(tmp_path / "missing.jsonl"))
    assert out.returncode == 2 and "cannot read" in out.stderr
    out = run(graspctl, "stream", "--local", "--requests", str(path))
    assert out.returncode == 2 and "--requests" in out.stderr and "does not take" in out.stderr
    out = run(graspctl, "solve", "--local", "--requests", str(path), "--request", str(path))
    assert out.returncode == 2
    out = run(graspctl, "solve", "--local", "--requests", str(path), "--batch-size", "0")
    assert out.returncode == 2 and "--batch-size" in out.stderr


def test_requests_file_against_graspd(graspctl, graspd, tmp_path):
    requests = [case(c) for c in CASES] * 3
    for i, r in enumerate(requests):
        r["grasp"]["id"] = f"jsonl-{i}"
    path = jsonl(tmp_path, requests)
    out = run(graspctl, "solve", "--server", graspd.address, "--requests", path, "--batch-size", "4",
              "--cold-start")
    if out.returncode == 4 and "UNIMPLEMENTED" in out.stderr:
        pytest.skip("this graspd answers SolveBatch with UNIMPLEMENTED: " + out.stderr.strip())
    assert out.returncode == 0, out.stderr + graspd.log()
    answers = [json.loads(line) for line in out.stdout.splitlines()]
    assert [a["graspId"] for a in answers] == [r["grasp"]["id"] for r in requests]
    local = run(graspctl, "solve", "--local", "--requests", path, "--cold-start")
    for a, b in zip(answers, (json.loads(x) for x in local.stdout.splitlines())):
        assert a["status"] == b["status"] == "OPTIMAL"
        np.testing.assert_allclose(forces(a), forces(b), rtol=1e-9, atol=1e-12)


def test_cold_start_shows_the_whole_run_of_a_warm_grasp(graspctl, graspd):
    request = os.path.join(DATA, CASES[0])
    first = run(graspctl, "solve", "--server", graspd.address, "--request", request)
    assert first.returncode == 0, first.stderr

    def initial_lines(*flags):
        out = run(graspctl, "stream", "--server", graspd.address, "--request", request, *flags)
        assert out.returncode == 0, out.stderr
        return sum(1 for line in out.stdout.splitlines() if re.match(r"initial +\d+ ", line))

    assert initial_lines() == 0  # the grasp id is warm: no initial phase
    assert initial_lines("--cold-start") == 65  # the paper's count
    out = run(graspctl, "solve", "--server", graspd.address, "--request", request, "--json",
              "--cold-start")
    assert json.loads(out.stdout)["warmStarted"] is False


def test_a_refused_solve_reads_as_locally(graspctl, graspd, tmp_path):
    # A margin the grasp cannot reach, with its quality asked for: graspd
    # refuses the Solve (FAILED_PRECONDITION) and sends the answer in its
    # trailer, so that --server prints what --local prints, quality included.
    request = case(CASES[0])
    request["options"] = {"initialMargin": 0.99, "reportQuality": True}
    path = tmp_path / "unreachable.json"
    path.write_text(json.dumps(request))
    local = run(graspctl, "solve", "--local", "--request", str(path), "--json")
    remote = run(graspctl, "solve", "--server", graspd.address, "--request", str(path), "--json")
    assert local.returncode == remote.returncode == 3, remote.stderr
    a, b = json.loads(local.stdout), json.loads(remote.stdout)
    assert a["status"] == b["status"] == "MARGIN_UNREACHABLE"
    assert a["message"] == b["message"] and a["quality"] == b["quality"]
    assert "quality" in b and b["quality"]["maxMargin"] > 0
    assert "MARGIN_UNREACHABLE: " in remote.stderr


# Calls graspd refused at capacity are sent again (--retries, default 4),
# against a stand-in that refuses on cue; bench, a load generator, counts
# refusals instead (no retries).
def test_solve_sends_a_call_refused_at_capacity_again(graspctl, tmp_path):
    from refusing_server import RefusingServer  # needs the Python client's stubs
    request = os.path.join(DATA, CASES[0])
    with RefusingServer(refusals=2) as server:
        out = run(graspctl, "solve", "--server", server.address, "--request", request, "--json")
        assert out.returncode == 0, out.stderr
        assert json.loads(out.stdout)["status"] == "OPTIMAL"
        lines = tmp_path / "two.jsonl"
        lines.write_text(open(request).read().replace("\n", " ") + "\n")
        out = run(graspctl, "solve", "--server", server.address, "--requests", str(lines))
        assert out.returncode == 0, out.stderr
        assert server.attempts == {"Solve": 3, "SolveBatch": 3}
    with RefusingServer(refusals=1) as server:
        out = run(graspctl, "solve", "--server", server.address, "--request", request,
                  "--retries", "0")
        assert out.returncode != 0
        assert "RESOURCE_EXHAUSTED" in out.stderr and "at capacity" in out.stderr, out.stderr
        assert server.attempts["Solve"] == 1
    out = run(graspctl, "solve", "--retries", "5", "--server", "127.0.0.1:1", "--request", request)
    assert out.returncode == 2 and "--retries" in out.stderr, out.stderr
