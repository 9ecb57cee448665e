"""Two hosts against one: collection over DDS, a Dask recording, DDP training (network namespaces as hosts).

    sudo .venv/bin/python bench/hosts.py [--quick] [--json docs/results/hosts.json]

Each "host" is a network namespace (tests/netns_helpers.py): traffic between them is UDP or
TCP over a veth, as between machines, but they share this machine's cores, so two
hosts here can reach 2x only with two idle cores. Every figure is one host's time
against two hosts' for the same work, measured one after the other, the one-host
run repeated after the two-host one (the baseline is the mean of the two):

- collect: ``mtd-launch collect`` of the same episodes, on one host, and with
  ``--hosts 2 --host-index i`` on each of two (a full stack per host, DDS in hosts mode);
- dask record: ``mtd dataset record --workers 1`` on one host, and ``--engine dask``
  with one worker on each of two hosts (the scheduler on the first);
- train: ``mtd train-gpt`` (1.2M, one thread) in one process, and under ``torchrun``
  with one rank on each of two hosts, at the same global batch (steps/s of the loop).
Needs root (``ip netns``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import Row, child_env, write_rows  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))  # the simulated hosts of the tests
from netns_helpers import Hosts, netns_refused  # noqa: E402

PY = sys.executable
DASK = str(Path(PY).with_name("dask"))
GOAL = 1.6


def timed(procs: list[subprocess.Popen], what: str, logs: list[Path]) -> float:
    start = time.perf_counter()
    for proc, log in zip(procs, logs):
        if proc.wait(3600):
            raise SystemExit(f"{what} failed:\n{log.read_text()[-3000:]}")
    return time.perf_counter() - start


def collect(hosts: Hosts, work: Path, n_hosts: int, episodes: int, tag: str) -> float:
    args = ["-m", "mtd_ros_nodes.launcher", "collect", "--policy", "rule", "--episodes", str(episodes),
            "--seed", "900"]
    logs = [work / f"collect_{tag}_{i}.log" for i in range(n_hosts)]
    start = time.perf_counter()
    procs = [hosts.popen(i, [PY, *args, "--hosts", str(n_hosts), "--host-index", str(i),
                             "--bag-dir", str(work / f"bags_{tag}_{i}"), *hosts.dds(i)], logs[i], env=child_env())
             for i in range(n_hosts)]
    timed(procs, f"collect on {n_hosts} host(s)", logs)
    return time.perf_counter() - start


def record(hosts: Hosts, work: Path, engine: str, episodes: int, tag: str) -> float:
    args = [PY, "-m", "mtd_ros.cli", "dataset", "record", "--policy", "rule", "--episodes", str(episodes),
            "--chunk", str(max(1, episodes // 2)), "--seed", "910", "--quiet", "-o", str(work / f"rec_{tag}")]
    if engine == "local":
        args += ["--workers", "1"]
    else:
        args += ["--engine", "dask", "--address", f"tcp://{hosts.addresses[0]}:8786"]
    log = work / f"record_{tag}.log"
    start = time.perf_counter()
    timed([hosts.popen(0, args, log)], f"record ({engine})", [log])
    return time.perf_counter() - start


def dask_cluster(hosts: Hosts, work: Path) -> list[subprocess.Popen]:
    scheduler = f"tcp://{hosts.addresses[0]}:8786"
    procs = [hosts.popen(0, [DASK, "scheduler", "--host", hosts.addresses[0], "--port", "8786", "--no-dashboard"],
                         work / "scheduler.log")]
    procs += [hosts.popen(i, [DASK, "worker", scheduler, "--host", hosts.addresses[i], "--nthreads", "1",
                              "--nworkers", "1", "--no-dashboard"], work / f"worker{i}.log") for i in range(2)]
    wait = f"from distributed import Client; Client('{scheduler}', timeout=60).wait_for_workers(2, timeout=120)"
    subprocess.run(hosts.command(0, [PY, "-c", wait]), check=True, timeout=300)
    return procs


def train(hosts: Hosts, work: Path, data: Path, n_hosts: int, steps: int, tag: str) -> float:
    args = ["-m", "mtd_ros.cli", "train-gpt", "--data", str(data), "--preset", "1.2M", "--steps", str(steps),
            "--eval-every", "0", "--threads", "1", "--quiet", "-o", str(work / f"gpt_{tag}")]
    logs = [work / f"train_{tag}_{i}.log" for i in range(n_hosts)]
    if n_hosts == 1:
        procs = [hosts.popen(0, [PY, *args], logs[0])]
    else:
        procs = [hosts.popen(i, [PY, "-m", "torch.distributed.run", "--nnodes", "2", "--node-rank", str(i),
                                 "--nproc-per-node", "1", "--master-addr", hosts.addresses[0], "--master-port",
                                 "29512", "--local-addr", hosts.addresses[i], *args], logs[i],
                             env={**child_env(), "GLOO_SOCKET_IFNAME": "eth0"}) for i in range(2)]
    timed(procs, f"train on {n_hosts} host(s)", logs)
    return json.loads((work / f"gpt_{tag}" / "run.json").read_text())["steps_per_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="each at its smallest (a smoke test)")
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args()
    refused = netns_refused()
    if refused:
        raise SystemExit(f"bench/hosts.py needs network namespaces: {refused}")
    episodes, rec_episodes, steps = (2, 2, 10) if args.quick else (20, 30, 80)
    rows, details = [], {}
    with tempfile.TemporaryDirectory(prefix="mtd_hosts_") as tmp:
        work = Path(tmp)
        data = work / "data"
        subprocess.run([PY, "-m", "mtd_ros.cli", "dataset", "record", "--backend", "twin", "--policy", "rule",
                        "--episodes", "50", "--seed", "70000", "--quiet", "-o", str(data)], check=True,
                       capture_output=True, timeout=600)
        hosts = Hosts(2, tag="b")
        try:
            one = [collect(hosts, work, 1, episodes, "one_a")]
            two = collect(hosts, work, 2, episodes, "two")
            one.append(collect(hosts, work, 1, episodes, "one_b"))
            details["collect_s"] = {"one": one, "two": two, "episodes_per_task": episodes}
            base = sum(one) / 2
            rows.append(Row("collect, 2 hosts (--hosts 2) against 1: wall time", two, base, "s", base / two,
                            f">= {GOAL}x", base / two >= GOAL, note=f"{episodes} episodes per task, rule"))
            procs = dask_cluster(hosts, work)
            try:
                one = [record(hosts, work, "local", rec_episodes, "one_a")]
                two = record(hosts, work, "dask", rec_episodes, "two")
                one.append(record(hosts, work, "local", rec_episodes, "one_b"))
            finally:
                for proc in procs:
                    proc.kill()
                    proc.wait()
            details["record_s"] = {"one": one, "two": two, "episodes_per_task": rec_episodes}
            base = sum(one) / 2
            rows.append(Row("dataset record, Dask on 2 hosts against 1 local worker: wall time", two, base, "s",
                            base / two, f">= {GOAL}x", base / two >= GOAL, note=f"{rec_episodes} episodes per task"))
            one = [train(hosts, work, data, 1, steps, "one_a")]
            two = train(hosts, work, data, 2, steps, "two")
            one.append(train(hosts, work, data, 1, steps, "one_b"))
            details["train_steps_per_s"] = {"one": one, "two": two, "steps": steps}
            base = sum(one) / 2
            rows.append(Row("train-gpt 1.2M, torchrun on 2 hosts against 1 process: steps/s", two, base, "steps/s",
                            two / base, f">= {GOAL}x", two / base >= GOAL, note=f"{steps} steps, batch 64, 1 thread "
                            "per rank"))
        finally:
            hosts.close()
    write_rows(args.json, rows, details)


if __name__ == "__main__":
    main()
