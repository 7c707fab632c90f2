"""A real graspd process on ephemeral loopback ports, for the pytest suites."""

import contextlib
import json
import os
import re
import signal
import subprocess
import tempfile
import time
import urllib.request

import pytest


def binary(name: str) -> str:
    """The built binary named by environment variable `name`, else skip."""
    path = os.environ.get(name)
    if not path or not os.path.exists(path):
        pytest.skip(f"{name} is not set to a built binary")
    return path


class Graspd:
    """One graspd process: .address ("127.0.0.1:port"), .metrics_port, .proc."""

    def __init__(self, proc, address, metrics_port, log_path):
        self.proc, self.address, self.metrics_port = proc, address, metrics_port
        self.log_path = log_path
        self.stopped_by_test = False  # set by a test that kills it on purpose

    def log(self) -> str:
        """What graspd has logged so far (for failure messages)."""
        with open(self.log_path) as f:
            return f.read()

    def metric(self, name: str, **labels) -> float:
        """The sum of /metrics' series `name` whose labels include these
        (0 when none is exported yet)."""
        url = f"http://127.0.0.1:{self.metrics_port}/metrics"
        text = urllib.request.urlopen(url, timeout=10).read().decode()
        total = 0.0
        for line in text.splitlines():
            m = re.match(rf"^{name}(\{{[^}}]*\}})? (\S+)$", line)
            if m and all(f'{k}="{v}"' in (m.group(1) or "") for k, v in labels.items()):
                total += float(m.group(2))
        return total


@contextlib.contextmanager
def running_graspd(*flags):
    """A graspd with these extra flags; SIGTERM (exit 0 expected) at the end.
    A graspd that died during the test (a crash) fails it, unless the test
    killed it on purpose and said so (server.stopped_by_test = True)."""
    path = binary("GRASPD_BINARY")
    with tempfile.TemporaryDirectory() as tmp:
        ready = os.path.join(tmp, "ready.json")
        log_path = os.path.join(tmp, "graspd.log")
        log = open(log_path, "w")
        proc = subprocess.Popen(
            [path, "--listen=127.0.0.1:0", "--metrics-listen=127.0.0.1:0",
             f"--ready-file={ready}", *flags], stdout=subprocess.DEVNULL, stderr=log)
        try:
            deadline = time.time() + 20
            while not os.path.exists(ready):
                if proc.poll() is not None or time.time() > deadline:
                    raise RuntimeError("graspd did not start: " + open(log_path).read())
                time.sleep(0.02)
            with open(ready) as f:
                ports = json.load(f)
            server = Graspd(proc, f"127.0.0.1:{ports['grpc_port']}", ports["metrics_port"],
                            log_path)
            yield server
            if proc.poll() is not None and not server.stopped_by_test:
                raise RuntimeError(f"graspd exited with {proc.returncode} during the test; "
                                   "its log:\n" + open(log_path).read())
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                assert proc.wait(timeout=15) == 0, open(log_path).read()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            log.close()


def self_signed_cert(directory):
    """A key and a certificate for 127.0.0.1 and localhost in directory (a
    pathlib.Path): (key, cert)."""
    key, cert = directory / "graspd.key", directory / "graspd.crt"
    made = subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
         "-subj", "/CN=localhost", "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost",
         "-keyout", str(key), "-out", str(cert)], capture_output=True, timeout=60)
    assert made.returncode == 0, made.stderr
    return key, cert
