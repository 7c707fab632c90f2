"""Headless Chromium (Debian's chromium) for the picture tests."""

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time

import pytest

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="session")
def chromium():
    binary = shutil.which("chromium")
    if binary is None:
        pytest.skip("chromium is not installed")
    profile = tempfile.mkdtemp(prefix="graspd-chromium-")

    def run(url, *extra, timeout=90):
        cmd = [binary, *FLAGS, f"--user-data-dir={profile}", *extra, url]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)

    yield run
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="session")
def graspctl():
    path = os.environ.get("GRASPCTL_BINARY")
    if not path:
        pytest.skip("GRASPCTL_BINARY is not set")
    return path


class DevToolsPage:
    """A page in headless Chromium driven over the DevTools protocol on a
    pipe (--remote-debugging-pipe: commands on fd 3, replies on fd 4), for
    pages that stream: the test waits for a condition the page sets rather
    than for a virtual-time budget, which a long-lived fetch does not hold."""

    def __init__(self, binary, profile, url, width=1200, height=1000):
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()

        def fds():  # after fork; close_fds would run after this and close them
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)

        self.proc = subprocess.Popen(
            [binary, *FLAGS, f"--user-data-dir={profile}", "--remote-debugging-pipe",
             f"--window-size={width},{height}", "about:blank"],
            preexec_fn=fds, close_fds=False, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._next, self._buffer, self._session = 0, b"", None
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self._session = self.call("Target.attachToTarget", targetId=target,
                                  flatten=True)["sessionId"]
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height,
                  deviceScaleFactor=1, mobile=False)
        self.call("Page.navigate", url=url)
        # Until the new document has loaded (evaluations may land in the old
        # one meanwhile).
        for _ in range(600):
            try:
                if self.evaluate("document.readyState === 'complete' && location.href") == url:
                    break
            except RuntimeError:
                pass
            time.sleep(0.05)

    def call(self, method, **params):
        self._next += 1
        message = {"id": self._next, "method": method, "params": params}
        if self._session and not method.startswith("Target."):
            message["sessionId"] = self._session
        os.write(self._to_chrome, json.dumps(message).encode() + b"\0")
        while True:
            while b"\0" not in self._buffer:
                chunk = os.read(self._from_chrome, 1 << 16)
                if not chunk:
                    raise RuntimeError("chromium closed its DevTools pipe")
                self._buffer += chunk
            raw, self._buffer = self._buffer.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._next:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def evaluate(self, expression):
        """The value of a JavaScript expression (a promise is awaited)."""
        result = self.call("Runtime.evaluate", expression=expression, awaitPromise=True,
                           returnByValue=True)
        if "exceptionDetails" in result:
            raise RuntimeError(str(result["exceptionDetails"]))
        return result["result"].get("value")

    def wait_for(self, expression, timeout=120):
        """Waits (in the page, polling every 50 ms) until expression is
        truthy; False after timeout seconds."""
        return self.evaluate(
            "new Promise((done) => { const end = Date.now() + %d;"
            " const poll = () => { if (document.body && (%s)) done(true); else if (Date.now() > end) done(false);"
            " else setTimeout(poll, 50); }; poll(); })" % (timeout * 1000, expression))

    def screenshot(self, path):
        data = self.call("Page.captureScreenshot", format="png")["data"]
        with open(path, "wb") as f:
            f.write(base64.b64decode(data))

    def close(self):
        try:
            self.call("Browser.close")
        except (RuntimeError, OSError):
            pass
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._to_chrome)
        os.close(self._from_chrome)


@pytest.fixture
def devtools_page():
    binary = shutil.which("chromium")
    if binary is None:
        pytest.skip("chromium is not installed")
    profile = tempfile.mkdtemp(prefix="graspd-chromium-")
    pages = []

    def open_page(url, **size):
        pages.append(DevToolsPage(binary, profile, url, **size))
        return pages[-1]

    yield open_page
    for p in pages:
        p.close()
    shutil.rmtree(profile, ignore_errors=True)
