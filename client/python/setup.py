"""setuptools glue (metadata: pyproject.toml): the stubs are generated from the
proto at build time into graspclient._pb (stubgen.py), and an sdist carries
the protos in proto/ so that it builds anywhere."""

import os
import shutil
import sys

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import stubgen  # noqa: E402


class BuildPyWithStubs(build_py):
    def run(self):
        super().run()
        stubgen.generate(os.path.join(self.build_lib, "graspclient", "_pb"))


class SdistWithProtos(sdist):
    def make_release_tree(self, base_dir, files):
        super().make_release_tree(base_dir, files)
        for relative, roots in ((stubgen.GRASP_PROTO, stubgen.GRASP_ROOTS),
                                (stubgen.HEALTH_PROTO, stubgen.HEALTH_ROOTS)):
            target = os.path.join(base_dir, "proto", relative)
            os.makedirs(os.path.dirname(target), exist_ok=True)
            shutil.copyfile(os.path.join(stubgen.find_root(relative, roots), relative), target)


setup(cmdclass={"build_py": BuildPyWithStubs, "sdist": SdistWithProtos})
