import os

import pytest

# Taichi's advanced IR optimisation off: the suite's many short runs compile
# 5-10 x faster, with the same results (ticeboom.runtime.compile_options).
# Set before Taichi starts; subprocesses of the tests inherit it.
os.environ.setdefault("TICEBOOM_ADVANCED_OPT", "0")

import ticeboom  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    """ti.init once per test process (CPU, f64). Threads: TICEBOOM_TEST_THREADS (default 1)."""
    ticeboom.init(arch="cpu", threads=int(os.environ.get("TICEBOOM_TEST_THREADS", "1")))
    yield


@pytest.fixture(scope="module")
def probe():
    """The narrow phase on arrays of poses (GeometryProbe of
    geometry_helpers.N_PROBE poses) for a geometry test module, after
    ti.init on 2 threads."""
    ticeboom.init(threads=2)
    from geometry_helpers import N_PROBE
    from ticeboom.engine.probe import GeometryProbe
    return GeometryProbe(N_PROBE)
