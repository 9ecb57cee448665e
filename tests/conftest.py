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
