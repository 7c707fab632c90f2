"""Headless Chromium (Debian's chromium) for the picture tests."""

import os
import shutil
import subprocess
import tempfile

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
