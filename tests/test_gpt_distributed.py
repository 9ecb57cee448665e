"""``train-gpt`` under torchrun (gloo on CPU): two ranks train the single process's model at the same global batch."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from netns_helpers import Hosts, netns_refused
from safetensors.torch import load_file

from mtd_ros.data.dataset import Dataset
from mtd_ros.data.inprocess import record_episodes
from mtd_ros.gpt.train import TrainConfig, train

TRAIN = ["--preset", "600K", "--n-layer", "1", "--n-embd", "32", "--n-head", "2", "--context", "8",
         "--batch-size", "16", "--steps", "30", "--log-every", "5", "--eval-every", "0", "--checkpoint-every", "10",
         "--dropout", "0", "--threads", "1", "--quiet"]
LOSS_TOLERANCE = 1e-5
"""absolute, on the logged loss: the ranks' sums run in another order than one process's"""
WEIGHT_TOLERANCE = 1e-5


def losses(out: Path) -> dict[int, float]:
    with open(out / "log.csv") as f:
        return {int(r["step"]): float(r["loss"]) for r in csv.DictReader(f)}


def assert_same_run(a: Path, b: Path) -> None:
    la, lb = losses(a), losses(b)
    assert la.keys() == lb.keys()
    assert all(abs(la[k] - lb[k]) <= LOSS_TOLERANCE for k in la), (la, lb)
    wa, wb = load_file(str(a / "gpt.safetensors")), load_file(str(b / "gpt.safetensors"))
    assert wa.keys() == wb.keys()
    for k in wa:
        assert torch.allclose(wa[k], wb[k], atol=WEIGHT_TOLERANCE), k


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    episodes = record_episodes("constant:action=1", episodes=2, seed=0)
    episodes += record_episodes("constant:action=2", episodes=1, seed=3)
    return Dataset.from_episodes(episodes).save(tmp_path_factory.mktemp("ddp") / "data")


@pytest.fixture(scope="module")
def single(data, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("one") / "run"
    subprocess.run([sys.executable, "-m", "mtd_ros.cli", "train-gpt", "--data", str(data), *TRAIN, "-o", str(out)],
                   check=True, capture_output=True, timeout=300)
    return out


def run_two_ranks(data: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--rdzv-backend", "c10d",
           "--rdzv-endpoint", "127.0.0.1:0", "-m", "mtd_ros.cli", "train-gpt", "--data", str(data), *TRAIN,
           "-o", str(out), *extra]
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo"}  # the ranks talk over loopback only
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)


def test_two_ranks_train_the_single_process_model_at_the_same_global_batch(data, single, tmp_path):
    run = run_two_ranks(data, tmp_path / "two")
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    assert_same_run(single, tmp_path / "two")
    assert run.stdout.count("wrote ") == 1  # rank 0 alone writes
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == ["gpt.json", "gpt.safetensors", "last",
                                                                    "log.csv", "run.json"]


def test_two_ranks_resume_a_killed_run_as_it_would_have_gone_on(data, single, tmp_path):
    """Killed after step 10 (its last/ written); two ranks continue it, rank 0 handing the state to rank 1."""
    from mtd_ros.cli.main import build_parser
    from mtd_ros.gpt.train import from_arguments

    out = tmp_path / "killed"
    config: TrainConfig = from_arguments(build_parser().parse_args(["train-gpt", "--data", str(data), *TRAIN,
                                                                    "-o", str(out)]))
    assert train(config, progress=False, stop_at=10) == {"stopped_at": 10}
    run = run_two_ranks(data, out, "--resume")
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    assert_same_run(single, out)


@pytest.mark.stack
@pytest.mark.skipif(netns_refused() is not None, reason=f"simulated hosts need network namespaces: {netns_refused()}")
def test_a_two_node_torchrun_across_two_hosts_equals_the_two_rank_run(data, single, tmp_path):
    """One rank on each of two network namespaces, the rendezvous on host 0's address, gloo over the veth."""
    two = run_two_ranks(data, tmp_path / "two")
    assert two.returncode == 0, two.stderr[-3000:]
    hosts = Hosts(2, tag="t")
    try:
        master = hosts.addresses[0]
        procs = [hosts.popen(i, [sys.executable, "-m", "torch.distributed.run", "--nnodes", "2", "--node-rank", str(i),
                                 "--nproc-per-node", "1", "--master-addr", master, "--master-port", "29511",
                                 "--local-addr", hosts.addresses[i], "-m", "mtd_ros.cli", "train-gpt",
                                 "--data", str(data), *TRAIN, "-o", str(tmp_path / f"node{i}")],
                             tmp_path / f"node{i}.log", env={**os.environ, "GLOO_SOCKET_IFNAME": "eth0"})
                 for i in range(2)]
        try:
            for i, proc in enumerate(procs):
                assert proc.wait(300) == 0, (tmp_path / f"node{i}.log").read_text()[-3000:]
        finally:
            for proc in procs:
                proc.kill()
                proc.wait()
    finally:
        hosts.close()
    assert not (tmp_path / "node1").exists()  # rank 1 writes nothing
    assert_same_run(tmp_path / "two", tmp_path / "node0")
