"""Starts a real graspd on ephemeral loopback ports for the tests."""

import json
import os
import signal
import subprocess
import tempfile
import time

import pytest


def _binary(name: str) -> str:
    path = os.environ.get(name)
    if not path or not os.path.exists(path):
        pytest.skip(f"{name} is not set to a built binary")
    return path


@pytest.fixture(scope="session")
def graspctl() -> str:
    return _binary("GRASPCTL_BINARY")


@pytest.fixture(scope="session")
def graspd():
    binary = _binary("GRASPD_BINARY")
    with tempfile.TemporaryDirectory() as tmp:
        ready = os.path.join(tmp, "ready.json")
        log = open(os.path.join(tmp, "graspd.log"), "w")
        proc = subprocess.Popen(
            [binary, "--listen=127.0.0.1:0", "--metrics-listen=127.0.0.1:0",
             f"--ready-file={ready}"], stdout=subprocess.DEVNULL, stderr=log)
        try:
            deadline = time.time() + 20
            while not os.path.exists(ready):
                if proc.poll() is not None or time.time() > deadline:
                    raise RuntimeError("graspd did not start")
                time.sleep(0.02)
            with open(ready) as f:
                ports = json.load(f)
            yield f"127.0.0.1:{ports['grpc_port']}"
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                assert proc.wait(timeout=15) == 0
            finally:
                if proc.poll() is None:
                    proc.kill()
                log.close()
