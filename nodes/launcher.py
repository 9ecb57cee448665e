"""mtd-launch: start the stack's nodes as processes, run the episodes, print the outcome table.

    mtd-launch drive --policy rule --tasks left straight right --episodes 3 --seed 0
    mtd-launch collect --policy expert --episodes 200 --bag-dir bags/expert_run

Stands in for ``ros2 launch`` (not on PyPI). Every node is its own process with
its output prefixed by its name. When the simulator has run its episodes the
others are stopped in order with SIGINT (decision, then the recorder, so the bag
is complete). The exit status is non-zero if any node failed. The table is read
from the episode events in the bag; with ``--no-record`` the bag goes to a
temporary folder that is removed afterwards.
"""

from __future__ import annotations

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

from mtd_ros.tasks import TASKS  # noqa: E402


@dataclass(frozen=True)
class Profile:
    help: str
    policy: str
    episodes: int
    record: bool
    """record the full bag by default"""
    lockstep_only: bool


PROFILES = {
    "drive": Profile("simulator + decision [+ recorder]: drive and print the outcome table", "rule", 3, True, False),
    "collect": Profile("simulator + decision + recorder in lockstep: record a data set", "expert", 50, True, True),
}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="mtd-launch", description=__doc__.split("\n")[0])
    parser.add_argument("profile", choices=sorted(PROFILES),
                        help="; ".join(f"{k}: {p.help}" for k, p in sorted(PROFILES.items())))
    parser.add_argument("--policy", help="policy spec name[:key=value,...] (drive: rule, collect: expert)")
    parser.add_argument("--policy-params", default="{}", help="JSON object of further policy arguments")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    parser.add_argument("--episodes", type=int, help="episodes per task (drive: 3, collect: 50)")
    parser.add_argument("--seed", type=int, default=0, help="episode i of every task uses seed + i")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--action-timeout", type=float, default=10.0, help="lockstep: seconds before decision_timeout")
    parser.add_argument("--traffic-density", type=float, help="chance per step that a car enters")
    parser.add_argument("--duration", type=float, help="episode length before a timeout [s]")
    parser.add_argument("--policy-frequency", type=int, help="decisions per second")
    parser.add_argument("--scenario", nargs="+", default=[], metavar="KEY=VALUE", help="more ScenarioConfig overrides")
    parser.add_argument("--bag-dir", help="bag folder to create (default: runs/<profile>_<date>_<time>)")
    parser.add_argument("--no-record", action="store_true", help="drive only: leave no bag")
    parser.add_argument("--namespace", default="", help="ROS namespace for every node, e.g. /car1")
    parser.add_argument("--params-file", help="ROS parameters YAML handed to every node (keys: simulator, decision, "
                        "recorder); the options above override it")
    args = parser.parse_args(argv)
    profile = PROFILES[args.profile]
    args.policy = args.policy or profile.policy
    args.episodes = profile.episodes if args.episodes is None else args.episodes
    if profile.lockstep_only and args.mode != "lockstep":
        parser.error(f"{args.profile} runs in lockstep only")
    if args.no_record and args.profile == "collect":
        parser.error("collect always records")
    return args


def ros_value(value: object) -> str:
    """A parameter value as ``-p name:=value`` needs it (YAML; floats keep their point)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(ros_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


class NodeProcess:
    """One node as a child process in its own session, its output forwarded with a prefix."""

    lock = threading.Lock()

    def __init__(self, name: str, module: str, params: dict[str, object], namespace: str = "",
                 params_file: str | None = None) -> None:
        self.name = name
        cmd = [sys.executable, "-u", "-m", f"mtd_ros_nodes.{module}", "--ros-args"]
        if namespace:
            cmd += ["-r", f"__ns:={namespace}"]
        if params_file:
            cmd += ["--params-file", params_file]
        for key, value in params.items():
            cmd += ["-p", f"{key}:={ros_value(value)}"]
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "RCUTILS_COLORIZED_OUTPUT": "0"}
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
                                     start_new_session=True, text=True, bufsize=1)
        self.thread = threading.Thread(target=self._forward, daemon=True)
        self.thread.start()

    def _forward(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self.lock:
                print(f"[{self.name}] {line.rstrip()}", flush=True)

    def poll(self) -> int | None:
        return self.proc.poll()

    def stop(self, timeout: float) -> int:
        """SIGINT, then SIGKILL if it has not exited within ``timeout`` seconds."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                print(f"[launch] {self.name} did not stop in {timeout:g} s, killing it", flush=True)
                self.proc.kill()
                self.proc.wait()
        self.thread.join(timeout=5)
        return self.proc.returncode


def outcome_table(bag: Path, label: str) -> str:
    from mtd_ros.bag import episode_events
    from mtd_ros.evaluation import EpisodeResult, format_table, summarise

    results = [EpisodeResult(e["episode"], e["task"], e["seed"], e["outcome"], e["return"], e["length"])
               for e in episode_events(bag) if e["event"] == "end"]
    if not results:
        return "no episode ended"
    return format_table({label: summarise(results)})


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    stamp = time.strftime("%Y%m%d_%H%M%S")
    temp = None
    if args.no_record:
        temp = Path(tempfile.mkdtemp(prefix="mtd_launch_"))
        bag = temp / "bag"
    else:
        bag = Path(args.bag_dir) if args.bag_dir else Path("runs") / f"{args.profile}_{stamp}"
        if bag.exists() and any(bag.iterdir()):
            print(f"mtd-launch: bag folder {bag} exists and is not empty", file=sys.stderr)
            return 2
    sim_params: dict[str, object] = {
        "tasks": args.tasks, "episodes": args.episodes, "seed": args.seed, "mode": args.mode,
        "action_timeout": args.action_timeout, "wait_recorders": 1,
    }
    for key in ("traffic_density", "duration", "policy_frequency"):
        if getattr(args, key) is not None:
            sim_params[key] = getattr(args, key)
    if args.scenario:
        sim_params["scenario"] = args.scenario
    recorder_params: dict[str, object] = {"output": str(bag)}

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    ns, pf = args.namespace, args.params_file
    recorder = NodeProcess("recorder", "recorder", recorder_params, ns, pf)
    decision_params = {"policy": args.policy, "policy_params": args.policy_params,
                       "wait_action_subscribers": 2}  # the simulator and the recorder
    decision = NodeProcess("decision", "decision", decision_params, ns, pf)
    simulator = NodeProcess("simulator", "simulator", sim_params, ns, pf)
    failed_early = None
    while simulator.poll() is None and not stop.is_set():
        for node in (decision, recorder):
            if node.poll() is not None:
                failed_early = node
        if failed_early:
            print(f"[launch] {failed_early.name} exited with {failed_early.poll()} before the simulator finished",
                  flush=True)
            break
        time.sleep(0.1)
    codes = {"simulator": simulator.stop(30.0), "decision": decision.stop(15.0), "recorder": recorder.stop(30.0)}
    failed = {name: code for name, code in codes.items() if code != 0}
    try:
        if (bag / "metadata.yaml").exists():
            print(outcome_table(bag, args.policy))
            if not args.no_record:
                print(f"bag: {bag}   (mtd bag info {bag})")
        elif bag.exists():
            print(f"mtd-launch: the bag {bag} was not finished; `mtd bag recover` salvages its complete chunks",
                  file=sys.stderr)
    finally:
        if temp is not None:
            shutil.rmtree(temp, ignore_errors=True)
    if failed or failed_early or stop.is_set():
        detail = ", ".join(f"{n} exited with {c}" for n, c in failed.items()) or "interrupted"
        print(f"mtd-launch: {detail}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
