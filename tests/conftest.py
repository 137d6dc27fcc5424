import numpy as np
import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING
wp.init()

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
