import os

import pytest

import ticeboom


@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    """ti.init once per test session (CPU, f64). Threads: TICEBOOM_TEST_THREADS (default 1)."""
    ticeboom.init(arch="cpu", threads=int(os.environ.get("TICEBOOM_TEST_THREADS", "1")))
    yield
