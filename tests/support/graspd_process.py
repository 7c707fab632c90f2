"""A real graspd process on ephemeral loopback ports, for the pytest suites."""

import contextlib
import json
import os
import signal
import subprocess
import tempfile
import time

import pytest


def binary(name: str) -> str:
    """The built binary named by environment variable `name`, else skip."""
    path = os.environ.get(name)
    if not path or not os.path.exists(path):
        pytest.skip(f"{name} is not set to a built binary")
    return path


class Graspd:
    """One graspd process: .address ("127.0.0.1:port"), .metrics_port, .proc."""

    def __init__(self, proc, address, metrics_port):
        self.proc, self.address, self.metrics_port = proc, address, metrics_port


@contextlib.contextmanager
def running_graspd(*flags):
    """A graspd with these extra flags; SIGTERM (exit 0 expected) at the end,
    unless the test already stopped it."""
    path = binary("GRASPD_BINARY")
    with tempfile.TemporaryDirectory() as tmp:
        ready = os.path.join(tmp, "ready.json")
        log = open(os.path.join(tmp, "graspd.log"), "w")
        proc = subprocess.Popen(
            [path, "--listen=127.0.0.1:0", "--metrics-listen=127.0.0.1:0",
             f"--ready-file={ready}", *flags], stdout=subprocess.DEVNULL, stderr=log)
        try:
            deadline = time.time() + 20
            while not os.path.exists(ready):
                if proc.poll() is not None or time.time() > deadline:
                    raise RuntimeError("graspd did not start")
                time.sleep(0.02)
            with open(ready) as f:
                ports = json.load(f)
            yield Graspd(proc, f"127.0.0.1:{ports['grpc_port']}", ports["metrics_port"])
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    assert proc.wait(timeout=15) == 0
                finally:
                    if proc.poll() is None:
                        proc.kill()
            log.close()
