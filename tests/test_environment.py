"""hopperfem.environment: what a calibration record says about the machine that made it."""

import argparse
import os

import numba
import numpy
import scipy

from hopperfem.commands.calibrate import benchmark_block
from hopperfem.environment import environment


def test_environment_names_the_installed_versions_and_the_cpu():
    env = environment()
    # the versions the imported modules report themselves (not importlib.metadata, which the code reads)
    assert env["packages"]["numpy"] == numpy.__version__
    assert env["packages"]["scipy"] == scipy.__version__
    assert env["packages"]["numba"] == numba.__version__
    assert env["cpus"] == os.cpu_count() and isinstance(env["cpu"], str) and env["cpu"]


def test_calibration_benchmark_block_carries_the_environment():
    res = {"timing": {"cpu_seconds": 1.0, "wall_seconds": 2.0, "stages": {}}, "commit": "abc", "date": "2026-12-18"}
    args = argparse.Namespace(quick=True, case="default", threads=1, processes=1)
    b = benchmark_block(res, args)
    assert b["command"] == "hopperfem calibrate --quick"
    assert b["environment"]["packages"]["numpy"] == numpy.__version__
