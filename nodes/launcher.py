"""mtd-launch: start the stack's nodes as processes, run the episodes, print the outcome table.

    mtd-launch drive --policy rule --tasks left straight right --episodes 3 --seed 0
    mtd-launch collect --policy expert --episodes 200 --bag-dir bags/expert_run

Stands in for ``ros2 launch`` (not on PyPI). Every node is its own process with
its output prefixed by its name. When the simulator has run its episodes the
others are stopped in order with SIGINT (decision, then the recorder, so the bag
is complete). The exit status is non-zero if any node failed. The table is read
from the episode events in the bag; with ``--no-record`` the bag goes to a
temporary folder that is removed afterwards.

Parameters, lowest precedence first: the profile's defaults (drive: policy rule,
3 episodes per task; collect: expert, 50), then ``--params-file``, then the
options given on the command line, as ``ros2 launch`` users expect. Only options
given explicitly are passed as ``-p`` overrides, so what the simulator ran is
known from the bag, not from these arguments.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from mtd_ros.tasks import TASKS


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
    parser.add_argument("--policy-params", help="JSON object of further policy arguments")
    parser.add_argument("--tasks", nargs="+", choices=TASKS, help="tasks to drive (default: all)")
    parser.add_argument("--episodes", type=int, help="episodes per task (drive: 3, collect: 50)")
    parser.add_argument("--seed", type=int, help="episode i of every task uses seed + i (default 0)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), help="default lockstep")
    parser.add_argument("--action-timeout", type=float, help="lockstep: seconds before decision_timeout (default 10)")
    parser.add_argument("--traffic-density", type=float, help="chance per step that a car enters")
    parser.add_argument("--duration", type=float, help="episode length before a timeout [s]")
    parser.add_argument("--policy-frequency", type=int, help="decisions per second")
    parser.add_argument("--scenario", nargs="+", default=[], metavar="KEY=VALUE", help="more ScenarioConfig overrides")
    parser.add_argument("--bag-dir", help="bag folder to create (default: runs/<profile>_<date>_<time>)")
    parser.add_argument("--no-record", action="store_true", help="drive only: leave no bag")
    parser.add_argument("--namespace", default="", help="ROS namespace for every node, e.g. /car1")
    parser.add_argument("--params-file", help="ROS parameters YAML handed to every node (keys: simulator, decision, "
                        "recorder); it overrides the profile's defaults, options given here override it")
    args = parser.parse_args(argv)
    profile = PROFILES[args.profile]
    if profile.lockstep_only and args.mode not in (None, "lockstep"):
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


def node_command(module: str, params: dict[str, object], namespace: str = "", params_file: str | None = None,
                 defaults: dict[str, object] | None = None, workdir: Path | None = None) -> list[str]:
    """The node's command line: ``defaults``, then the params file, then ``params``, the last value winning.

    rcl applies parameter entries in the order their node names first appear: every
    ``-p`` goes to ``/**``, so a ``-p`` after a params file loses to the file's own
    entry for the node. With a file, ``params`` therefore go into a second file in
    ``workdir``, under the node's full name, after the user's.
    """
    def flags(values: dict[str, object]) -> list[str]:
        return [arg for key, value in values.items() for arg in ("-p", f"{key}:={ros_value(value)}")]

    cmd = [sys.executable, "-u", "-m", f"mtd_ros_nodes.{module}", "--ros-args"]
    if namespace:
        cmd += ["-r", f"__ns:={namespace}"]
    cmd += flags(defaults or {})
    if not params_file:
        return cmd + flags(params)
    cmd += ["--params-file", params_file]
    if params:
        full_name = "/".join(("", *filter(None, namespace.split("/")), module))
        lines = [f"{full_name}:", "  ros__parameters:", *(f"    {k}: {ros_value(v)}" for k, v in params.items())]
        path = (workdir or Path(tempfile.mkdtemp(prefix="mtd_launch_"))) / f"{module}_overrides.yaml"
        path.write_text("\n".join(lines) + "\n")
        cmd += ["--params-file", str(path)]
    return cmd


def given(args: argparse.Namespace, *names: str) -> dict[str, object]:
    """The options among ``names`` that were given on the command line (their default is None)."""
    return {name: getattr(args, name) for name in names if getattr(args, name) is not None}


class NodeProcess:
    """One node as a child process in its own session, its output forwarded with a prefix."""

    lock = threading.Lock()

    def __init__(self, name: str, module: str, params: dict[str, object], namespace: str = "",
                 params_file: str | None = None, defaults: dict[str, object] | None = None,
                 workdir: Path | None = None) -> None:
        self.name = name
        cmd = node_command(module, params, namespace, params_file, defaults, workdir)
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


def policy_label(bag: Path) -> str:
    """The policy the decision node ran, as its first recorded action names it."""
    from mtd_ros.bag import read_messages, topic_names
    from mtd_ros.messages import ACTION, MessageError, decode

    topics = [t for t in topic_names(bag) if t.rsplit("/", 1)[-1] == "action"]
    for msg in read_messages(bag, topics) if topics else ():
        try:
            return decode(msg.text(), ACTION)["policy"]
        except (MessageError, ValueError):
            continue
    return "policy"


def outcome_table(bag: Path, label: str | None = None) -> str:
    """Per-task outcomes of the episodes that ended in the bag; ``label`` defaults to the recorded policy."""
    from mtd_ros.bag import episode_events
    from mtd_ros.evaluation import EpisodeResult, format_table, summarise

    label = label or policy_label(bag)
    results = [EpisodeResult(e["episode"], e["task"], e["seed"], e["outcome"], e["return"], e["length"])
               for e in episode_events(bag) if e["event"] == "end"]
    if not results:
        return "no episode ended"
    return format_table({label: summarise(results)})


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    stamp = time.strftime("%Y%m%d_%H%M%S")
    if args.no_record:
        bag = None
    else:
        bag = Path(args.bag_dir) if args.bag_dir else Path("runs") / f"{args.profile}_{stamp}"
        if bag.exists() and any(bag.iterdir()):
            print(f"mtd-launch: bag folder {bag} exists and is not empty", file=sys.stderr)
            return 2
    temp = Path(tempfile.mkdtemp(prefix="mtd_launch_"))  # parameter overrides, the bag of --no-record
    bag = bag or temp / "bag"
    profile = PROFILES[args.profile]
    sim_params = {**given(args, "tasks", "episodes", "seed", "mode", "action_timeout", "traffic_density",
                          "duration", "policy_frequency"), "wait_recorders": 1}
    if profile.lockstep_only:
        sim_params["mode"] = "lockstep"
    if args.scenario:
        sim_params["scenario"] = args.scenario
    recorder_params: dict[str, object] = {"output": str(bag)}

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    ns, pf = args.namespace, args.params_file
    recorder = NodeProcess("recorder", "recorder", recorder_params, ns, pf, workdir=temp)
    decision_params = {**given(args, "policy", "policy_params"),
                       "wait_action_subscribers": 2}  # the simulator and the recorder
    # the scenario the simulator runs, for a policy that models the ego (the rule: max speed, period)
    decision_scenario = [*args.scenario, *([f"policy_frequency={args.policy_frequency}"] if args.policy_frequency else [])]
    if decision_scenario:
        decision_params["scenario"] = decision_scenario
    decision = NodeProcess("decision", "decision", decision_params, ns, pf, {"policy": profile.policy}, temp)
    simulator = NodeProcess("simulator", "simulator", sim_params, ns, pf, {"episodes": profile.episodes}, temp)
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
            print(outcome_table(bag, args.policy))  # None: the policy named in the bag
            if not args.no_record:
                print(f"bag: {bag}   (mtd bag info {bag})")
        elif bag.exists():
            print(f"mtd-launch: the bag {bag} was not finished; `mtd bag recover` salvages its complete chunks",
                  file=sys.stderr)
    finally:
        shutil.rmtree(temp, ignore_errors=True)
    if failed or failed_early or stop.is_set():
        detail = ", ".join(f"{n} exited with {c}" for n, c in failed.items()) or "interrupted"
        print(f"mtd-launch: {detail}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
