"""The in-process jobs on a cluster engine give the local pool's output (mtd_ros.core.engines)."""

from __future__ import annotations

import pytest

from mtd_ros.core.engines import EngineError, check_engine, executor
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.data.record import record
from mtd_ros.eval.evaluation import evaluate

RUN = {"policy": "random:seed=3", "teacher": "rule", "beta": 0.5, "tasks": ["left", "right"], "episodes": 3,
       "seed": 40, "chunk": 2, "scenario": ScenarioConfig().to_dict(), "command": "test"}


@pytest.fixture(scope="module")
def scheduler():
    """A Dask cluster of two single-threaded worker processes on 127.0.0.1, reached by its address."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_a_dask_cluster_records_the_dataset_of_the_local_pool(scheduler, tmp_path):
    local = record(RUN, tmp_path / "local", workers=2, progress=False)
    dask = record(RUN, tmp_path / "dask", workers=2, progress=False, engine="dask", address=scheduler)
    files = [tmp_path / name / "data.safetensors" for name in ("dask", "local")]
    assert files[0].read_bytes() == files[1].read_bytes()
    assert dask.episodes == local.episodes == 6


def test_a_dask_cluster_evaluates_the_episodes_of_one_process(scheduler):
    one = evaluate("rule", ["left", "right"], 2, 7, workers=1, progress=False)
    assert evaluate("rule", ["left", "right"], 2, 7, workers=2, progress=False, engine="dask",
                    address=scheduler) == one


def test_engine_mistakes_fail_before_any_work():
    with pytest.raises(EngineError, match="unknown engine 'spark'"):
        check_engine("spark", None)
    with pytest.raises(EngineError, match="--address names a Dask scheduler or a Ray head"):
        check_engine("local", "tcp://10.0.0.1:8786")
    with pytest.raises(EngineError, match="unknown engine"):
        evaluate("rule", ["left"], 1, 0, engine="spark", progress=False)


def test_without_an_address_dask_starts_a_local_cluster_a_concurrent_futures_executor():
    with executor("dask", workers=1) as pool:
        assert pool.submit(sum, [1, 2, 3]).result() == 6


def test_a_ray_cluster_evaluates_the_episodes_of_one_process():
    pytest.importorskip("ray", reason="--engine ray is the optional extra ray (pip install -e '.[ray]')")
    one = evaluate("rule", ["left"], 2, 7, workers=1, progress=False)
    assert evaluate("rule", ["left"], 2, 7, workers=2, progress=False, engine="ray") == one
