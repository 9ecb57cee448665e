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

Every value is checked before any node starts (a bad policy, episode count,
seed or scenario override ends here, exit 2, one line, no bag folder). Each run
has an identity, ``run_id``: its nodes are named ``simulator_<run_id>``,
``decision_<run_id>``, ``recorder_<run_id>``, every message they publish carries
it, and they ignore (and count) messages of other runs on the same topics, so
two launches on one ROS domain do not spoil each other. The table says when such
messages were seen.

``--shadow gpt`` (drive, any number of specs) adds a decision node per spec in
namespace ``<namespace>/shadow/<name>`` (its policy's name; ``_2``, ``_3`` where
names repeat) on the same observations: the recorder records its actions, the
simulator executes only the driver's, and ``mtd swap <name>`` hands the car to it
while the run goes. A shadow takes its spec and the scenario, not the params file
(whose ``decision`` entry is the driver's). A shadow that exits does not end the run.

``--live`` serves the drive as it happens on a Foxglove WebSocket,
``ws://localhost:8765`` (``--live-port``; ``--live-address`` to open it to other
hosts): connect Foxglove or Lichtblick with "Open connection". The recorder serves
it (``live:=true``, the view of ``mtd-viz``), so the view sees every step and adds no
process; nothing waits for a viewer, unless ``--live-wait`` asks to start the first
episode only once one watches.

Each finished episode prints a line: its task, outcome and steps, and the running
success per task.

Several hosts (docs/hosts.md): ``--dds-address IP --dds-peers IP,...`` puts every
node's DDS on this host's address and 127.0.0.1 only; ``--roles sim,decide,record``
starts only those nodes here, the others on other hosts with the same options and
``--run-id``; ``collect --hosts N --host-index i`` runs host i's share of the seeds.
"""

from __future__ import annotations

import argparse
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Callable

from tqdm import tqdm

from mtd_ros.cli import HelpFormatter, OneLineParser, plain
from mtd_ros.core.params import UsageError
from mtd_ros.core.tasks import TASKS
from mtd_ros.eval.bag_outcomes import outcome_table, render_hint
from mtd_ros.sim.simulation import split_episodes
from mtd_ros.views.live import DEFAULT_HOST, DEFAULT_PORT
from mtd_ros_nodes.dds import use_hosts
from mtd_ros_nodes.launch_params import (  # noqa: F401
    PROFILES,
    check,
    given,
    node_command,
    read_params_file,
)
from mtd_ros_nodes.shadows import shadow_namespace, shadow_topics
from mtd_ros_nodes.supervise import NodeProcess, Pair

ROLES = ("simulator", "decision", "recorder")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = OneLineParser(prog="mtd-launch", description=plain(__doc__), formatter_class=HelpFormatter)
    parser.add_argument("profile", choices=sorted(PROFILES),
                        help="; ".join(f"{k}: {p.help}" for k, p in sorted(PROFILES.items())))
    parser.add_argument("--policy", help="policy spec name[:key=value,...] (default drive: rule, collect: expert); "
                                         "policies: %(deployable)s")
    parser.add_argument("--policy-params", help="JSON object of further policy arguments")
    parser.add_argument("--tasks", nargs="+", choices=TASKS, help="tasks to drive (default: all)")
    parser.add_argument("--episodes", type=int, help="episodes per task (drive: 3, collect: 50)")
    parser.add_argument("--seed", type=int, help="episode i of every task uses seed + i (default 0)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), help="stepping (default lockstep)")
    parser.add_argument("--action-timeout", type=float, help="lockstep: seconds before decision_timeout (default 10)")
    parser.add_argument("--traffic-density", type=float, help="chance per step that a car enters (default 0.6)")
    parser.add_argument("--duration", type=float, help="episode length before a timeout [s] (default 40)")
    parser.add_argument("--policy-frequency", type=int, help="decisions per second (default 1)")
    parser.add_argument("--teacher", help="policy spec the simulator labels every state with, recorded on the "
                        "teacher topic (e.g. oracle)")
    parser.add_argument("--shadow", nargs="+", action="extend", default=[], metavar="SPEC",
                        help="drive only: policy specs of decision nodes in shadow mode, each in namespace "
                             "shadow/<policy name>: recorded, never executed until `mtd swap <name>`")
    parser.add_argument("--scenario", nargs="+", default=[], metavar="KEY=VALUE",
                        help="more ScenarioConfig overrides, e.g. spawn_distance=50.0")
    parser.add_argument("--bag-dir", help="bag folder to create (default: runs/<profile>_<date>_<time>)")
    parser.add_argument("--no-record", action="store_true", help="drive only: leave no bag")
    parser.add_argument("--scene", action="store_true", help="add a Foxglove 3D scene topic to the bag (/mtd/scene)")
    parser.add_argument("--live", action="store_true", help="watch it live: a Foxglove WebSocket server for Foxglove "
                                                             "or Lichtblick, 'Open connection'")
    parser.add_argument("--live-port", type=int, default=DEFAULT_PORT, help="--live: port (default %(default)s)")
    parser.add_argument("--live-address", default=DEFAULT_HOST,
                        help="--live: address to bind (default %(default)s, this machine only; e.g. 0.0.0.0 opens it "
                             "to other hosts)")
    parser.add_argument("--live-wait", action="store_true", help="--live: start the first episode only once a viewer "
                                                                  "watches the scene")
    parser.add_argument("--namespace", default="", help="ROS namespace for every node, e.g. /car1")
    parser.add_argument("--pairs", type=int, default=1,
                        help="simulator/decision(/recorder) sets side by side, one per core: set i runs in namespace "
                             "<namespace>/pair<i>, records to <bag-dir>/pair<i> and drives its own share of the "
                             "episodes (contiguous seed ranges: together they are the seeds one set would run)")
    parser.add_argument("--params-file", help="ROS parameters YAML handed to every node (keys: simulator, decision, "
                        "recorder); it overrides the profile's defaults, options given here override it")
    several = parser.add_argument_group("several hosts (docs/hosts.md)")
    several.add_argument("--dds-address", help="DDS hosts mode: this host's address; every node binds there and on "
                         "127.0.0.1 only, and discovers its peers by unicast (default: loopback only)")
    several.add_argument("--dds-peers", default="", help="--dds-address: the other hosts' addresses, IP,IP,...")
    several.add_argument("--roles", default=",".join(ROLE_NAMES), type=roles,
                         help="the nodes to start here, of sim,decide,record (default: all); the others run on "
                              "other hosts, launched with the same options and --run-id")
    several.add_argument("--run-id", help="join the run of this identity (printed by the launch that started it; "
                                          "default: a new one)")
    several.add_argument("--hosts", type=int, default=1, help="collect: the hosts sharing the seeds")
    several.add_argument("--host-index", type=int, default=0,
                         help="--hosts: this host's share of the seeds, 0..hosts-1 (contiguous ranges: together "
                              "they are the seeds one host would run)")
    args = parser.parse_args(argv)
    profile = PROFILES[args.profile]
    if profile.lockstep_only and args.mode not in (None, "lockstep"):
        parser.error(f"{args.profile} runs in lockstep only")
    if args.no_record and args.profile == "collect":
        parser.error("collect always records")
    if args.pairs < 1:
        parser.error(f"--pairs must be at least 1, got {args.pairs}")
    if args.shadow and args.profile != "drive":
        parser.error("--shadow is for drive: collect records the data of one policy")
    if args.live and args.pairs > 1:
        parser.error("--live serves one simulator: use --pairs 1")
    if (args.live_wait or args.live_port != DEFAULT_PORT or args.live_address != DEFAULT_HOST) and not args.live:
        parser.error("--live-port, --live-address and --live-wait go with --live")
    if not 0 <= args.live_port <= 65535:
        parser.error(f"--live-port must be a port number, got {args.live_port}")
    if args.dds_peers and not args.dds_address:
        parser.error("--dds-peers goes with --dds-address (this host's own address)")
    if args.run_id is not None and not re.fullmatch(r"[A-Za-z0-9]+", args.run_id):
        parser.error(f"--run-id must be letters and digits (it ends the node names), got {args.run_id!r}")
    if args.hosts < 1 or not 0 <= args.host_index < args.hosts:
        parser.error(f"--host-index must be in 0..{args.hosts - 1} (--hosts {args.hosts}), got {args.host_index}")
    if args.hosts > 1 and args.profile != "collect":
        parser.error("--hosts is for collect: a drive across hosts splits roles (--roles), not seeds")
    if args.live and "recorder" not in args.roles:
        parser.error("--live is served by the recorder: add record to --roles")
    if args.shadow and "decision" not in args.roles:
        parser.error("--shadow starts decision nodes: add decide to --roles")
    return args


ROLE_NAMES = {"sim": "simulator", "decide": "decision", "record": "recorder"}


def roles(text: str) -> tuple[str, ...]:
    """``sim,decide,record`` (any of them, any order) as node roles."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [n for n in names if n not in ROLE_NAMES]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"roles are {','.join(ROLE_NAMES)}; got {text!r}")
    return tuple(ROLE_NAMES[n] for n in ROLE_NAMES if n in names)


EPISODE_LINE = re.compile(r"\]: episode (\d+) \((\w+), seed (\d+)\): (arrived|crashed|timeout|decision_timeout), "
                          r"return [-\d.]+, (\d+) steps")


class Tally:
    """Finished episodes per task as the simulator reports them, for a line per episode."""

    def __init__(self, tasks: list[str], total: int) -> None:
        self.total = total
        self.runs = {t: [0, 0] for t in tasks}
        """task -> [arrived, finished]"""

    def add(self, line: str) -> str | None:
        """The launcher's line for a simulator line that ends an episode (None for any other line)."""
        match = EPISODE_LINE.search(line)
        if not match:
            return None
        episode, task, seed, outcome, steps = match.groups()
        counts = self.runs.setdefault(task, [0, 0])
        counts[0] += outcome == "arrived"
        counts[1] += 1
        done = sum(n for _, n in self.runs.values())
        success = ", ".join(f"{t} {a}/{n}" for t, (a, n) in self.runs.items())
        return (f"[launch] episode {done}/{self.total}: {task} (seed {seed}) {outcome} in {steps} steps | "
                f"success so far: {success}")


def port_free(address: str, port: int) -> bool:
    """Whether a server could listen on ``address:port`` now (port 0: always)."""
    import socket

    family = socket.AF_INET6 if ":" in address else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((address, port))
        except OSError:
            return False
    return True


def node_parameters(args: argparse.Namespace, run_id: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """The simulator's and the decision node's parameters from the options given (the rest is their defaults)."""
    profile = PROFILES[args.profile]
    sim_params = {**given(args, "tasks", "episodes", "seed", "mode", "action_timeout", "traffic_density",
                          "duration", "policy_frequency", "teacher"), "wait_recorders": 1, "run_id": run_id}
    if profile.lockstep_only:
        sim_params["mode"] = "lockstep"
    if args.scenario:
        sim_params["scenario"] = args.scenario
    decision_params = {**given(args, "policy", "policy_params"), "run_id": run_id,
                       "wait_action_subscribers": 2}  # the simulator and the recorder
    if sim_params.get("mode") == "realtime":  # answers are due within the period: a check plays what fits
        from mtd_ros_nodes.decision import REALTIME_DEADLINE

        decision_params["deadline"] = REALTIME_DEADLINE
    # the scenario the simulator runs, for a policy that models the ego (the rule: max speed, period)
    decision_scenario = [*args.scenario, *([f"policy_frequency={args.policy_frequency}"] if args.policy_frequency
                                           else [])]
    if decision_scenario:
        decision_params["scenario"] = decision_scenario
    if "simulator" not in args.roles:  # it runs on another host: end when its publishers are gone
        decision_params["peer_timeout"] = PEER_TIMEOUT
    return sim_params, decision_params


PEER_TIMEOUT = 5.0
"""s without a publisher before a node whose simulator runs on another host finishes (a DDS lease is 4 s)"""


def start_pairs(args: argparse.Namespace, shares: list[tuple[int, int]], run_id: str, names: dict[str, str],
                sim_params: dict[str, Any], decision_params: dict[str, Any], shadows: dict[str, str],
                params_file: str | None, bag: Path, temp: Path, simulator_line: Callable[[str], bool]) -> list[Pair]:
    """Start every pair's recorder, decision node, shadows and simulator, in that order."""
    profile = PROFILES[args.profile]
    shadow_params = {k: v for k, v in decision_params.items() if k != "policy_params"}
    pairs: list[Pair] = []
    for i, (episodes, seed) in enumerate(shares):
        one = len(shares) == 1
        ns = args.namespace if one else f"{args.namespace.rstrip('/')}/pair{i}"
        tag = "" if one else f"{i}"
        work = temp / f"pair{i}"
        work.mkdir()
        pair_bag = bag if one else bag / f"pair{i}"
        recorder_params = {"output": str(pair_bag), "run_id": run_id, **({"scene": True} if args.scene else {})}
        if args.live:
            recorder_params.update(live=True, live_address=args.live_address, live_port=args.live_port,
                                   **({"live_wait": True} if args.live_wait else {}))
        if shadows:
            recorder_params["topics"] = shadow_topics(shadows)
        pair_sim = {**sim_params, **({} if one else {"episodes": episodes, "seed": seed})}
        if "simulator" not in args.roles:
            recorder_params["peer_timeout"] = PEER_TIMEOUT
        recorder = (NodeProcess(f"recorder{tag}", "recorder", recorder_params, ns, params_file, workdir=work,
                                node_name=names["recorder"]) if "recorder" in args.roles else None)
        decision = (NodeProcess(f"decision{tag}", "decision", decision_params, ns, params_file,
                                {"policy": profile.policy}, work, names["decision"])
                    if "decision" in args.roles else None)
        observations = "/".join(("", *filter(None, ns.split("/")), "mtd", "observation"))
        shadow_nodes = [
            NodeProcess(f"shadow {name}{tag}", "decision", {**shadow_params, "policy": spec},
                        shadow_namespace(ns, name), node_name=names["decision"],
                        remaps={"mtd/observation": observations})
            for name, spec in shadows.items()]
        simulator = (NodeProcess(f"simulator{tag}", "simulator", pair_sim, ns, params_file,
                                 {"episodes": profile.episodes}, work, names["simulator"], on_line=simulator_line)
                     if "simulator" in args.roles else None)
        pairs.append(Pair(simulator, decision, recorder, pair_bag, shadow_nodes))
    return pairs


def supervise(pairs: list[Pair], stop: threading.Event) -> NodeProcess | None:
    """Wait for the simulators to finish; the node that failed before them, if one did (a shadow may go).

    Where the simulators run on other hosts, wait for this host's nodes instead: they
    finish once the simulator's publishers are gone (``PEER_TIMEOUT``).
    """
    gone: set[str] = set()

    def running(p: Pair) -> bool:
        if p.simulator is not None:
            return p.simulator.poll() is None
        return any(n.poll() is None for n in (p.decision, p.recorder) if n is not None)

    while any(running(p) for p in pairs) and not stop.is_set():
        failed_early = None
        for p in pairs:
            for node in (p.decision, p.recorder):
                if node is None or p.simulator is None:
                    continue
                if node.poll() is not None and p.simulator.poll() is None:
                    failed_early = node
            for node in p.shadows:  # the car does not need a shadow: the run goes on without it
                if node.poll() is not None and node.name not in gone:
                    gone.add(node.name)
                    print(f"[launch] {node.name} exited with {node.poll()}; the run goes on without it (a swap to "
                          "it is refused; if the car followed it, the fallback drives)", flush=True)
        if failed_early:
            print(f"[launch] {failed_early.name} exited with {failed_early.poll()} before the simulator finished",
                  flush=True)
            return failed_early
        time.sleep(0.1)
    return None


def stop_in_order(pairs: list[Pair]) -> dict[str, int]:
    """Simulators, then decision nodes, then recorders (so the bag holds every answer); their exit codes."""
    codes = {p.simulator.name: p.simulator.stop(30.0) for p in pairs if p.simulator is not None}
    codes.update({node.name: node.stop(15.0) for p in pairs for node in p.deciders})
    codes.update({p.recorder.name: p.recorder.stop(30.0) for p in pairs if p.recorder is not None})
    return codes


def report(args: argparse.Namespace, pairs: list[Pair], shadows: dict[str, str]) -> None:
    """The outcome table from the finished bags, where they are and how to look at them."""
    done = [p.bag for p in pairs if (p.bag / "metadata.yaml").exists()]
    if done:
        print(outcome_table(done, args.policy))  # None: the policy named in the bag
        if not args.no_record:
            for b in done:
                print(f"bag: {b}   (mtd bag info {b})")
            print(render_hint(done[0]))
            if shadows:
                print(f"compare the shadows with the driver: mtd bag compare {done[0]}")
    for p in pairs:
        if p.bag not in done and p.bag.exists():
            print(f"mtd-launch: the bag {p.bag} was not finished; `mtd bag recover` salvages its complete "
                  "chunks", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    stamp = time.strftime("%Y%m%d_%H%M%S")
    run_id = args.run_id or uuid.uuid4().hex[:8]
    names = {role: f"{role}_{run_id}" for role in ROLES}
    sim_params, decision_params = node_parameters(args, run_id)
    temp = Path(tempfile.mkdtemp(prefix="mtd_launch_"))  # parameter files, the bag of --no-record
    try:
        bag = None if args.no_record else Path(args.bag_dir) if args.bag_dir else Path("runs") / f"{args.profile}_{stamp}"
        if bag is not None and bag.exists() and (not bag.is_dir() or any(bag.iterdir())):
            raise UsageError(f"bag folder {bag} exists and is not empty: choose another --bag-dir")
        params_file, file_values = (read_params_file(args.params_file, names, temp) if args.params_file
                                    else (None, {role: {} for role in ROLES}))
        sim, shadows = check(args, sim_params, decision_params, file_values)
        if args.dds_address:  # the nodes started below inherit the hosts profile
            use_hosts(args.dds_address, args.dds_peers)
        if args.live and not port_free(args.live_address, args.live_port):
            raise UsageError(f"--live: cannot listen on {args.live_address}:{args.live_port} (taken, or not an "
                             "address of this machine): choose another --live-port")
    except ValueError as exc:  # UsageError, PolicyError and the scenario's own checks
        shutil.rmtree(temp, ignore_errors=True)
        print(f"mtd-launch: {exc}", file=sys.stderr)
        return 2
    bag = bag or temp / "bag"
    if args.hosts > 1:  # this host's share of the seeds; within it, pairs as on one host
        share = dict(enumerate(split_episodes(sim["episodes"], sim["seed"], args.hosts))).get(args.host_index)
        if share is None:
            shutil.rmtree(temp, ignore_errors=True)
            print(f"mtd-launch: --host-index {args.host_index} has no episodes ({sim['episodes']} per task over "
                  f"{args.hosts} hosts)", file=sys.stderr)
            return 2
        sim["episodes"], sim["seed"] = sim_params["episodes"], sim_params["seed"] = share
    shares = split_episodes(sim["episodes"], sim["seed"], args.pairs)
    total = sum(n for n, _ in shares) * len(sim["tasks"])
    bar = (tqdm(total=total, unit="ep", desc=f"{args.profile}, {len(shares)} pair(s)", smoothing=0.1)
           if args.profile == "collect" or len(shares) > 1 else None)

    tally = Tally(sim["tasks"], total)

    def simulator_line(line: str) -> bool:
        """Count finished episodes on the bar (instead of printing each one), or add the running success."""
        summary = tally.add(line)
        if summary is None:
            return True
        if bar is not None:
            with NodeProcess.lock:
                bar.update()
            return False
        with NodeProcess.lock:
            tqdm.write(f"[simulator] {line.rstrip()}")
            tqdm.write(summary)
        return False

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    here = [names[r] for r in ROLES if r in args.roles]
    print(f"[launch] run {run_id}: nodes {', '.join(here)}"
          + ("" if len(here) == len(ROLES) else f" here (the others on other hosts, launched with --run-id {run_id})")
          + (f", {len(shares)} pairs in namespaces {args.namespace.rstrip('/')}/pair<i>" if len(shares) > 1 else ""),
          flush=True)
    if shadows:
        print(f"[launch] shadows: {', '.join(f'{n} ({s})' for n, s in shadows.items())}, each in "
              f"{shadow_namespace(args.namespace, '<name>')}; hand the car to one while it drives: "
              f"mtd swap {next(iter(shadows))}", flush=True)
    try:
        pairs = start_pairs(args, shares, run_id, names, sim_params, decision_params, shadows, params_file, bag,
                            temp, simulator_line)
        failed_early = supervise(pairs, stop)
        codes = stop_in_order(pairs)
    finally:  # a launcher that fails leaves no node running
        for node in NodeProcess.started:
            if node.poll() is None:
                node.stop(5.0)
    if bar is not None:
        bar.close()
    failed = {name: code for name, code in codes.items() if code != 0}
    try:
        report(args, pairs, shadows)
    finally:
        shutil.rmtree(temp, ignore_errors=True)
    if failed or failed_early or stop.is_set():
        detail = ", ".join(f"{n} exited with {c}" for n, c in failed.items()) or "interrupted"
        print(f"mtd-launch: {detail}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
