#!/usr/bin/env python3
"""Generates graspclient's gRPC stubs into the private package graspclient._pb.

protoc (Debian's protobuf-compiler) with grpc_python_plugin (Debian's
protobuf-compiler-grpc) writes grasp/v1/grasp_pb2{,_grpc}.py and
grpc/health/v1/health_pb2{,_grpc}.py; their imports of each other are then
rewritten from the top-level packages `grasp.v1` and `grpc.health.v1` to
`graspclient._pb.grasp.v1` and `graspclient._pb.grpc.health.v1`. So nothing is
installed at the top level (a planner's own `grasp` package is not shadowed),
while the descriptors keep their canonical file names (grasp/v1/grasp.proto,
grpc/health/v1/health.proto), as graspd and grpcio's health package use.

Used by setup.py (pip install) and by client/python/CMakeLists.txt (build/python):
    stubgen.py --out DIR/graspclient/_pb [--protoc PROTOC] [--plugin PLUGIN]
               [--grasp-proto-root DIR] [--health-proto-root DIR]
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
GRASP_PROTO = "grasp/v1/grasp.proto"
HEALTH_PROTO = "grpc/health/v1/health.proto"
PACKAGE = "graspclient._pb"

# Where the protos are found, first match wins: proto/ beside this file (an
# sdist carries its copies there), then the checkout's proto/ and Debian's
# grpc-proto.
GRASP_ROOTS = [os.path.join(HERE, "proto"), os.path.normpath(os.path.join(HERE, "..", "..", "proto"))]
HEALTH_ROOTS = [os.path.join(HERE, "proto"), "/usr/share/grpc-proto"]


def find_root(relative: str, roots) -> str:
    for root in roots:
        if os.path.isfile(os.path.join(root, relative)):
            return root
    raise FileNotFoundError(f"{relative} not found under any of: {', '.join(roots)}")


def find_tool(name: str, explicit=None) -> str:
    path = explicit or shutil.which(name)
    if not path:
        raise FileNotFoundError(f"{name} not found (Debian: apt-get install protobuf-compiler "
                                "protobuf-compiler-grpc)")
    return path


def _rewrite(path: str) -> None:
    with open(path) as f:
        text = f.read()
    for proto_package in ("grasp.v1", "grpc.health.v1"):
        text = re.sub(rf"^from {re.escape(proto_package)} import ",
                      f"from {PACKAGE}.{proto_package} import ", text, flags=re.M)
        # The generated classes' __module__ (the builder's module name).
        text = re.sub(rf"'{re.escape(proto_package)}\.(\w+_pb2)'",
                      rf"'{PACKAGE}.{proto_package}.\1'", text)
    with open(path, "w") as f:
        f.write(text)


def generate(out: str, protoc=None, plugin=None, grasp_root=None, health_root=None) -> list:
    """Writes the stubs and their __init__.py files under out (the _pb folder)."""
    protoc = find_tool("protoc", protoc)
    plugin = find_tool("grpc_python_plugin", plugin)
    grasp_root = grasp_root or find_root(GRASP_PROTO, GRASP_ROOTS)
    health_root = health_root or find_root(HEALTH_PROTO, HEALTH_ROOTS)
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        for root, proto in ((grasp_root, GRASP_PROTO), (health_root, HEALTH_PROTO)):
            subprocess.run([protoc, f"--proto_path={root}", f"--python_out={tmp}",
                            f"--grpc_python_out={tmp}", f"--plugin=protoc-gen-grpc_python={plugin}",
                            os.path.join(root, proto)], check=True)
        for dirpath, _, files in os.walk(tmp):
            rel = os.path.relpath(dirpath, tmp)
            target = os.path.normpath(os.path.join(out, rel))
            os.makedirs(target, exist_ok=True)
            for name in files:
                shutil.copyfile(os.path.join(dirpath, name), os.path.join(target, name))
                _rewrite(os.path.join(target, name))
                written.append(os.path.join(target, name))
    for dirpath, _, _ in os.walk(out):
        init = os.path.join(dirpath, "__init__.py")
        if not os.path.exists(init):
            open(init, "w").close()
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="the graspclient/_pb folder to write")
    p.add_argument("--protoc")
    p.add_argument("--plugin")
    p.add_argument("--grasp-proto-root")
    p.add_argument("--health-proto-root")
    a = p.parse_args(argv)
    generate(a.out, a.protoc, a.plugin, a.grasp_proto_root, a.health_proto_root)
    return 0


if __name__ == "__main__":
    sys.exit(main())
