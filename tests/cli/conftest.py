"""Fixtures of the CLI tests."""

from __future__ import annotations

import shutil

import pytest


@pytest.fixture(scope="module")
def working_point_copy(tmp_path_factory):
    """``copy(rpm, load)``: a copy of a cached synthetic working point (bench + truth) in a
    fresh temporary folder, so that a test's outputs never land beside the cache's files."""
    from vsensor.io.bench import truth_path_for
    from vsensor.testcell.grid import bench_path

    def copy(rpm: float, load: float):
        src = bench_path(rpm, load)
        dst = tmp_path_factory.mktemp("wp") / src.name
        shutil.copy2(src, dst)
        shutil.copy2(truth_path_for(src), truth_path_for(dst))
        return dst

    return copy
