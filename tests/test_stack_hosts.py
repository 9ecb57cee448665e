"""The stack across hosts: network namespaces joined by a bridge stand in for machines (tests/netns_helpers.py).

Across namespaces Fast DDS carries the data by UDP over the veth, as between hosts.
Traffic goes only to loopback and to the addresses these tests give the namespaces.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from netns_helpers import Hosts, netns_refused
from stack_helpers import TIMEOUT

from mtd_ros import bag
from mtd_ros.core.procstat import inet_sockets
from mtd_ros.data.build import BuildOptions, build
from mtd_ros.data.inprocess import record_episodes
from mtd_ros.eval.evaluation import evaluate

TALK = str(Path(__file__).with_name("netns_talk.py"))
LAUNCH = [sys.executable, "-m", "mtd_ros_nodes.launcher"]

refused = netns_refused()
pytestmark = pytest.mark.skipif(refused is not None, reason=f"simulated hosts need network namespaces: {refused}")


@pytest.fixture(scope="module")
def hosts():
    made = Hosts(2)
    try:
        yield made
    finally:
        made.close()


def listen(hosts: Hosts, host: int, options: list[str], timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(hosts.command(host, [sys.executable, TALK, "sub", "--timeout", str(timeout), *options]),
                          capture_output=True, text=True, timeout=timeout + TIMEOUT)


def test_a_message_crosses_hosts_with_the_hosts_profile_and_binds_only_the_named_addresses(hosts, tmp_path):
    talker = hosts.popen(0, [sys.executable, TALK, "pub", *hosts.dds(0)], tmp_path / "pub.log")
    try:
        got = listen(hosts, 1, hosts.dds(1), TIMEOUT)
        assert got.returncode == 0 and got.stdout.startswith("hello"), got.stdout + got.stderr
        sockets = inet_sockets(talker.pid)
        assert any(s.protocol == "udp" for s in sockets), sockets
        assert {s.address for s in sockets} <= {"127.0.0.1", hosts.addresses[0]}, sockets
    finally:
        talker.kill()
        talker.wait()


def test_with_the_loopback_profile_nothing_crosses(hosts, tmp_path):
    talker = hosts.popen(0, [sys.executable, TALK, "pub"], tmp_path / "pub.log")
    try:  # the hosts-mode listener above heard the same talker within a second or two
        got = listen(hosts, 1, [], 8.0)
        assert got.returncode == 3 and "nothing received" in got.stdout, got.stdout + got.stderr
    finally:
        talker.kill()
        talker.wait()


def test_a_drive_split_across_hosts_gives_the_episodes_of_mtd_evaluate(hosts, tmp_path):
    """Simulator and recorder on host 0, the decision node on host 1, one run identity."""
    tasks, seed = ["left", "right"], 3
    common = ["drive", "--policy", "rule", "--tasks", *tasks, "--episodes", "1", "--seed", str(seed),
              "--run-id", "split1"]
    decide = hosts.popen(1, [*LAUNCH, *common, "--roles", "decide", *hosts.dds(1)], tmp_path / "decide.log")
    try:
        folder = tmp_path / "bag"
        run = subprocess.run(hosts.command(0, [*LAUNCH, *common, "--roles", "sim,record", "--bag-dir", str(folder),
                                               *hosts.dds(0)]), capture_output=True, text=True, timeout=6 * TIMEOUT)
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
        assert decide.wait(TIMEOUT) == 0, (tmp_path / "decide.log").read_text()
    finally:
        decide.kill()
        decide.wait()
    assert "decision_split1 here" in (tmp_path / "decide.log").read_text()
    expected = evaluate("rule", tasks, 1, seed, progress=False)
    ends = [e for e in bag.episode_events(folder) if e["event"] == "end"]
    assert [(e["task"], e["outcome"], e["length"]) for e in ends] == [(r.task, r.outcome, r.length) for r in expected]


def test_collect_over_two_hosts_builds_the_dataset_of_one_in_process_record(hosts, tmp_path):
    driver, tasks, episodes, seed = "constant:action=2", ["left", "right"], 3, 40
    runs = [hosts.popen(i, [*LAUNCH, "collect", "--policy", driver, "--tasks", *tasks, "--episodes", str(episodes),
                            "--seed", str(seed), "--hosts", "2", "--host-index", str(i),
                            "--bag-dir", str(tmp_path / f"host{i}"), *hosts.dds(i)], tmp_path / f"host{i}.log")
            for i in range(2)]
    try:
        for i, run in enumerate(runs):
            assert run.wait(6 * TIMEOUT) == 0, (tmp_path / f"host{i}.log").read_text()[-3000:]
    finally:
        for run in runs:
            run.kill()
            run.wait()
    data = build([tmp_path / "host0", tmp_path / "host1"], BuildOptions(mix="all"), progress=False)
    expected = record_episodes(driver, tasks, episodes, seed)
    key = lambda e: (e.seed, tasks.index(e.task))  # noqa: E731
    got = sorted((data.episode(i) for i in range(data.episodes)), key=key)
    assert [(g.task, g.seed) for g in got] == [(w.task, w.seed) for w in sorted(expected, key=key)]
    for g, w in zip(got, sorted(expected, key=key)):
        assert (g.outcome, g.length, g.actions.tolist()) == (w.outcome, w.length, w.actions.tolist())
        assert np.array_equal(g.obs, w.obs)


def test_a_dask_scheduler_and_workers_on_two_hosts_record_the_local_pools_dataset(hosts, tmp_path):
    """Scheduler and a worker on host 0, a worker on host 1, each bound to its host's address."""
    dask = str(Path(sys.executable).with_name("dask"))
    scheduler = f"tcp://{hosts.addresses[0]}:8786"
    procs = [hosts.popen(0, [dask, "scheduler", "--host", hosts.addresses[0], "--port", "8786", "--no-dashboard"],
                         tmp_path / "scheduler.log")]
    procs += [hosts.popen(i, [dask, "worker", scheduler, "--host", hosts.addresses[i], "--nthreads", "1",
                              "--nworkers", "1", "--no-dashboard"], tmp_path / f"worker{i}.log") for i in range(2)]
    record = ["mtd_ros.cli", "dataset", "record", "--policy", "random:seed=3", "--tasks", "left", "right",
              "--episodes", "4", "--chunk", "2", "--seed", "40", "--quiet"]
    try:
        wait = f"from distributed import Client; Client('{scheduler}', timeout=60).wait_for_workers(2, timeout=60)"
        ready = subprocess.run(hosts.command(0, [sys.executable, "-c", wait]), capture_output=True, text=True,
                               timeout=2 * TIMEOUT)
        assert ready.returncode == 0, ready.stderr[-2000:] + (tmp_path / "worker1.log").read_text()[-2000:]
        run = subprocess.run(hosts.command(0, [sys.executable, "-m", *record, "--engine", "dask", "--address",
                                               scheduler, "-o", str(tmp_path / "dask")]),
                             capture_output=True, text=True, timeout=4 * TIMEOUT)
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()
    local = subprocess.run([sys.executable, "-m", *record, "--workers", "2", "-o", str(tmp_path / "local")],
                           capture_output=True, text=True, timeout=4 * TIMEOUT)
    assert local.returncode == 0, local.stderr[-2000:]
    files = [tmp_path / name / "data.safetensors" for name in ("dask", "local")]
    assert files[0].read_bytes() == files[1].read_bytes()
    log = (tmp_path / "worker1.log").read_text()
    assert hosts.addresses[1] in log, log[-2000:]  # the worker on host 1 served at its own address
