import sys
from pathlib import Path

import numpy as np
import pytest
import warp as wp

# tests/ mirrors warp_sro/'s folders; the shared helpers (reference/, interrupting.py, crash_driver.py)
# sit in tests/ itself, importable from every folder
sys.path.insert(0, str(Path(__file__).parent))

wp.config.log_level = wp.LOG_WARNING
from warp_sro.base import device as _device  # noqa: E402

_device.init()  # wp.init(), without the CUDA-driver line on a machine without a driver

DEVICES = ["cpu"] + [f"cuda:{i}" for i in range(wp.get_cuda_device_count())]


def pytest_generate_tests(metafunc):
    if "device" in metafunc.fixturenames:
        metafunc.parametrize("device", DEVICES)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def poison(a):
    """Fill a Warp array with NaN (floats) or -1 (ints) so unwritten elements fail a comparison."""
    a.fill_(float("nan") if a.dtype in (wp.float32, wp.float64) else -1)
    return a


@pytest.fixture(scope="module")
def ray_for_module():
    """Ray, once a test of this module has started it (``local_ray``), is shut down when the
    module's tests are done: an idle Ray's processes would take CPU from the tests that follow."""
    yield
    if "ray" in sys.modules:
        sys.modules["ray"].shutdown()


@pytest.fixture
def local_ray(ray_for_module):
    """One local Ray for the in-process sweep and ``--workers`` tests of a module, started on first
    use and kept until the module's tests are done (a sweep or a sharded run uses the Ray it finds
    and leaves it up): each test then saves Ray's start and stop, about 7 s on a 2-core machine.
    The process's SIGINT/SIGTERM handlers are kept (``sharding.ray_init``). A test that needs a Ray
    of its own shuts this one down first (``ray.shutdown()``); the next test starts it again."""
    ray = pytest.importorskip("ray")
    from warp_sro.runs import sharding

    sharding.ray_init(None, 2)
    yield ray
