"""graspctl bench against a real graspd: what it reports is what the server saw."""

import json
import os
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "support"))
from graspd_process import binary, running_graspd, self_signed_cert  # noqa: E402

REQUEST = os.path.join(HERE, "..", "data", "paper_wrench_margin20.json")


@pytest.fixture(scope="module")
def graspctl():
    return binary("GRASPCTL_BINARY")


def bench(graspctl, server, *flags, check=True):
    out = subprocess.run([graspctl, "bench", "--server", server.address, "--request", REQUEST,
                          "--json", *flags], capture_output=True, text=True, timeout=60)
    if check:
        assert out.returncode == 0, f"{out.stdout}\n{out.stderr}\ngraspd's log:\n{server.log()}"
    return out, (json.loads(out.stdout) if out.stdout.strip() else None)


def test_closed_loop_counts_match_the_server_and_warmup_is_not_counted(graspctl):
    with running_graspd() as server:
        _, r = bench(graspctl, server, "--concurrency", "2", "--duration", "1",
                     "--warmup", "2")
        served = server.metric("graspd_requests_total", rpc="Solve", code="OK")
    assert r["rpc"] == "solve" and r["concurrency"] == 2 and r["warmup_seconds"] == 2
    assert r["errors"] == {}
    assert r["ok"] > 0 and 0.9 < r["seconds"] < 3  # the measured phase only (not 3 s)
    assert r["rps"] == pytest.approx(r["ok"] / r["seconds"], rel=0.01)
    assert served > r["ok"]  # the warm-up's calls reached the server too
    lat = r["latency_seconds"]
    assert 0 < lat["p50"] <= lat["p90"] <= lat["p99"] <= lat["p99_9"]


def test_open_loop_holds_its_rate_and_ids_fill_the_cache(graspctl):
    with running_graspd() as server:
        _, r = bench(graspctl, server, "--rate", "200", "--duration", "2", "--ids", "50")
        entries = server.metric("graspd_cache_entries")
    assert r["rate"] == 200 and r["ids"] == 50
    # 400 due, minus any still due at the end (a stall of up to 0.4 s of a
    # loaded machine near the end leaves that many unsent)
    assert 320 <= r["ok"] <= 401
    assert entries == 50


@pytest.mark.parametrize("rpc,counted", [("check", None), ("stream", "StreamIterations")])
def test_check_and_stream(graspctl, rpc, counted):
    with running_graspd() as server:
        _, r = bench(graspctl, server, "--rpc", rpc, "--duration", "0.5")
        assert r["rpc"] == rpc and r["ok"] > 0 and r["errors"] == {}
        if counted:
            assert server.metric("graspd_requests_total", rpc=counted, code="OK") >= r["ok"]
        else:
            assert server.metric("graspd_requests_total", rpc="Solve") == 0


def test_errors_are_counted_by_code_and_exit_4(graspctl, tmp_path):
    token = tmp_path / "token"
    token.write_text("s3cret\n")
    with running_graspd(f"--auth-token-file={token}") as server:
        out, r = bench(graspctl, server, "--duration", "0.5", check=False)
    assert out.returncode == 4
    assert r["ok"] == 0 and r["errors"]["UNAUTHENTICATED"] > 0


@pytest.mark.parametrize("flags,message", [
    (["--rpc", "fly"], "--rpc: needs one of solve, stream, check, not 'fly'"),
    (["--warmup", "-1"], "--warmup: needs a number >= 0, not '-1'"),
    (["--rate", "fast"], "--rate: needs a number >= 0, not 'fast'"),
    (["--concurrency", "2.5"], "--concurrency: needs a whole number >= 0, not '2.5'"),
])
def test_bad_flags_exit_2_with_a_message(graspctl, flags, message):
    out = subprocess.run([graspctl, "bench", "--server", "127.0.0.1:1", "--request", REQUEST,
                          *flags], capture_output=True, text=True, timeout=30)
    assert out.returncode == 2
    assert message in out.stderr


def test_tls_ca_is_honoured(graspctl, tmp_path):
    key, cert = self_signed_cert(tmp_path)
    with running_graspd(f"--tls-cert={cert}", f"--tls-key={key}") as server:
        _, r = bench(graspctl, server, "--tls-ca", str(cert), "--duration", "0.5")
        assert r["ok"] > 0 and r["errors"] == {}
        # Without the roots that signed it, the server is not trusted.
        out, r = bench(graspctl, server, "--tls", "--duration", "0.5", check=False)
        assert out.returncode == 4 and r["ok"] == 0
