import os


def _domain() -> str:
    """Each test run a ROS domain of its own, and under ``pytest -n N`` each worker one of its own."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")  # gw0, gw1, ...
    if worker is None:
        return os.environ.get("ROS_DOMAIN_ID") or str(1 + os.getpid() % 101)
    base = os.environ.get("ROS_DOMAIN_ID") or int(os.environ.get("PYTEST_XDIST_TESTRUNUID", "0")[:8], 16)
    return str(1 + (int(base) + int(worker.removeprefix("gw"))) % 101)


# DDS must never leave loopback.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = _domain()


def pytest_collection_modifyitems(config, items):
    """Every test in ``tests/test_stack_*.py`` starts real node processes: it is a ``stack`` test."""
    import pytest

    for item in items:
        if item.path.name.startswith("test_stack_"):
            item.add_marker(pytest.mark.stack)


def pytest_configure(config):
    """Compile the Numba kernels once, before any test (and before xdist's workers start, which then load them from
    the cache): so that no test, and no node a test starts, pays the first compile (~15 s) against its timeouts."""
    if hasattr(config, "workerinput"):
        return
    import numpy as np

    from mtd_ros.core.features import normalise
    from mtd_ros.policies import make_policy
    from mtd_ros.twin.batch import TwinBatch

    normalise(np.zeros((2, 6)))
    make_policy("gpt")  # its decoding step and its rule_map's kernels
    batch = TwinBatch(2, "left")
    batch.reset([0, 1])
    batch.step([1, 1])
