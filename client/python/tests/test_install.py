"""The package as a planner installs it: pip install --no-build-isolation
into a venv with Debian's packages (offline), used from outside the checkout
next to a planner's own top-level `grasp` package."""

import os
import subprocess
import sys
import tarfile
import textwrap

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
PACKAGE = os.path.normpath(os.path.join(HERE, ".."))
SYSTEM_PYTHON = "/usr/bin/python3"

# Run by the venv's interpreter in a folder that holds a planner's own
# `grasp` package: graspclient must neither shadow it nor be shadowed.
PLANNER = textwrap.dedent("""
    import json, sys
    import grasp
    import graspclient, graspclient.aio
    from graspclient import Grasp, GraspClient
    assert grasp.PLANNER_OWN, grasp.__file__
    positions = [[-35.3553, 0, 35.3553], [0, 50, 0], [-25, -43.3013, 0], [30.6186, 17.6777, 35.3553]]
    normals = [[-p / 50.0 for p in row] for row in positions]
    g = Grasp(positions, normals, friction=0.5, torsional_friction=1.0)
    with GraspClient(sys.argv[1]) as client:
        s = client.solve(g, force=[0, 0, -5])
    print(json.dumps({"version": graspclient.__version__, "file": graspclient.__file__,
                      "status": s.status, "safe": s.safe}))
""")


def clean_env():
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME") and not k.startswith("PIP_")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    env["PIP_NO_INDEX"] = "1"  # offline: everything from Debian's packages
    return env


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    if not os.path.exists(SYSTEM_PYTHON):
        pytest.skip("needs Debian's /usr/bin/python3")
    path = tmp_path_factory.mktemp("venv")
    subprocess.run([SYSTEM_PYTHON, "-m", "venv", "--system-site-packages", str(path)],
                   check=True, env=clean_env())
    return path


def pip(venv, *args, cwd):
    return subprocess.run([str(venv / "bin" / "pip"), *args], cwd=cwd, env=clean_env(),
                          check=True, capture_output=True, text=True)


def planner_folder(tmp_path):
    own = tmp_path / "planner" / "grasp"
    own.mkdir(parents=True)
    (own / "__init__.py").write_text("PLANNER_OWN = True\n")
    (tmp_path / "planner" / "plan.py").write_text(PLANNER)
    return tmp_path / "planner"


def use(venv, folder, address):
    out = subprocess.run([str(venv / "bin" / "python"), "plan.py", address], cwd=folder,
                         env=clean_env(), check=True, capture_output=True, text=True)
    import json
    return json.loads(out.stdout)


def installed_top_level(venv):
    out = subprocess.run([str(venv / "bin" / "python"), "-c",
                          "import importlib.metadata as m; "
                          "print(m.distribution('graspclient').read_text('top_level.txt') or ''); "
                          "print('\\n'.join(str(f) for f in m.files('graspclient')))"],
                         cwd="/", env=clean_env(), check=True, capture_output=True, text=True)
    return out.stdout.split()


def test_pip_install_from_the_checkout_from_another_folder(venv, tmp_path, graspd):
    pip(venv, "install", "--no-build-isolation", PACKAGE, cwd=tmp_path)
    files = installed_top_level(venv)
    assert "graspclient/_pb/grasp/v1/grasp_pb2.py" in files
    assert "graspclient/_pb/grasp/v1/grasp_pb2_grpc.py" in files
    assert not [f for f in files if f.startswith(("grasp/", "grpc_health/", "grpc/"))], files
    got = use(venv, planner_folder(tmp_path), graspd)
    assert got["file"].startswith(str(venv)), got
    assert (got["status"], got["safe"]) == ("OPTIMAL", True)
    sys.path.insert(0, PACKAGE)
    try:
        import graspclient
        assert got["version"] == graspclient.__version__
    finally:
        sys.path.remove(PACKAGE)


def test_an_sdist_carries_the_protos_and_builds_elsewhere(venv, tmp_path, graspd):
    dist = tmp_path / "dist"
    subprocess.run([SYSTEM_PYTHON, "setup.py", "-q", "sdist", "-d", str(dist)], cwd=PACKAGE,
                   env=clean_env(), check=True, capture_output=True)
    (sdist,) = dist.iterdir()
    with tarfile.open(sdist) as tar:
        names = tar.getnames()
    root = names[0].split("/")[0]
    assert f"{root}/proto/grasp/v1/grasp.proto" in names
    assert f"{root}/proto/grpc/health/v1/health.proto" in names
    with tarfile.open(sdist) as tar, open(os.path.join(PACKAGE, "..", "..", "proto", "grasp",
                                                       "v1", "grasp.proto"), "rb") as f:
        assert tar.extractfile(f"{root}/proto/grasp/v1/grasp.proto").read() == f.read()
    # pip unpacks the sdist in a temporary folder and builds it there, away
    # from the checkout's proto/.
    pip(venv, "install", "--no-build-isolation", "--force-reinstall", "--no-deps", str(sdist),
        cwd=tmp_path)
    got = use(venv, planner_folder(tmp_path), graspd)
    assert (got["status"], got["safe"]) == ("OPTIMAL", True)


def test_the_build_tree_package_uses_the_private_namespace():
    import graspclient
    import graspclient._proto as proto
    assert proto.pb.__name__ == "graspclient._pb.grasp.v1.grasp_pb2"
    assert proto.pb.DESCRIPTOR.name == "grasp/v1/grasp.proto"  # the canonical file name
    assert proto.health_pb2.DESCRIPTOR.name == "grpc/health/v1/health.proto"
    top = os.path.dirname(os.path.dirname(graspclient.__file__))
    assert not os.path.exists(os.path.join(top, "grasp"))
    assert "grasp" not in sys.modules or not hasattr(sys.modules["grasp"], "v1")
