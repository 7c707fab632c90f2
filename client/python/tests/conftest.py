"""Starts real graspd processes on ephemeral loopback ports for the tests."""

import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "..", "tests", "support"))
from graspd_process import binary, running_graspd  # noqa: E402  (shared with tests/client)

__all__ = ["running_graspd"]


@pytest.fixture(scope="session")
def graspctl() -> str:
    return binary("GRASPCTL_BINARY")


@pytest.fixture(scope="session")
def graspd():
    with running_graspd() as server:
        yield server.address
