"""Helpers for tests of RPCs that graspd may not implement yet."""

import contextlib

import grpc
import pytest

from graspclient import GraspError


@contextlib.contextmanager
def skip_if_unimplemented(rpc: str):
    """Skips the test when graspd answers `rpc` with UNIMPLEMENTED (a server
    built before the RPC existed); every other outcome is the test's."""
    try:
        yield
    except GraspError as e:
        if e.code == grpc.StatusCode.UNIMPLEMENTED:
            pytest.skip(f"this graspd answers {rpc} with UNIMPLEMENTED")
        raise


def example(name: str):
    """Imports client/python/examples/<name>.py as a module."""
    import importlib.util
    import os
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples", name + ".py")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
