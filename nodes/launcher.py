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
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from tqdm import tqdm

from mtd_ros.cli import HelpFormatter, OneLineParser, plain
from mtd_ros.core.params import UsageError
from mtd_ros.core.tasks import TASKS

ROLES = ("simulator", "decision", "recorder")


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
    parser.add_argument("--namespace", default="", help="ROS namespace for every node, e.g. /car1")
    parser.add_argument("--pairs", type=int, default=1,
                        help="simulator/decision(/recorder) sets side by side, one per core: set i runs in namespace "
                             "<namespace>/pair<i>, records to <bag-dir>/pair<i> and drives its own share of the "
                             "episodes (contiguous seed ranges: together they are the seeds one set would run)")
    parser.add_argument("--params-file", help="ROS parameters YAML handed to every node (keys: simulator, decision, "
                        "recorder); it overrides the profile's defaults, options given here override it")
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
                 defaults: dict[str, object] | None = None, workdir: Path | None = None,
                 node_name: str | None = None, remaps: dict[str, str] | None = None) -> list[str]:
    """The node's command line: ``defaults``, then the params file, then ``params``, the last value winning.

    rcl applies parameter entries in the order their node names first appear: every
    ``-p`` goes to ``/**``, so a ``-p`` after a params file loses to the file's own
    entry for the node. With a file, ``params`` therefore go into a second file in
    ``workdir``, under the node's full name, after the user's. ``node_name`` renames
    the node (``-r __node:=``); the params file must then use that name.
    """
    def flags(values: dict[str, object]) -> list[str]:
        return [arg for key, value in values.items() for arg in ("-p", f"{key}:={ros_value(value)}")]

    cmd = [sys.executable, "-u", "-m", f"mtd_ros_nodes.{module}", "--ros-args"]
    if namespace:
        cmd += ["-r", f"__ns:={namespace}"]
    if node_name and node_name != module:
        cmd += ["-r", f"__node:={node_name}"]
    for source, target in (remaps or {}).items():
        cmd += ["-r", f"{source}:={target}"]
    cmd += flags(defaults or {})
    if not params_file:
        return cmd + flags(params)
    cmd += ["--params-file", params_file]
    if params:
        full_name = "/".join(("", *filter(None, namespace.split("/")), node_name or module))
        lines = [f"{full_name}:", "  ros__parameters:", *(f"    {k}: {ros_value(v)}" for k, v in params.items())]
        path = (workdir or Path(tempfile.mkdtemp(prefix="mtd_launch_"))) / f"{node_name or module}_overrides.yaml"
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
                 workdir: Path | None = None, node_name: str | None = None,
                 on_line: Callable[[str], bool] | None = None, remaps: dict[str, str] | None = None) -> None:
        self.name = name
        self.on_line = on_line
        cmd = node_command(module, params, namespace, params_file, defaults, workdir, node_name, remaps)
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "RCUTILS_COLORIZED_OUTPUT": "0"}
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
                                     start_new_session=True, text=True, bufsize=1)
        self.thread = threading.Thread(target=self._forward, daemon=True)
        self.thread.start()

    def _forward(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if self.on_line is not None and not self.on_line(line):
                continue
            with self.lock:
                tqdm.write(f"[{self.name}] {line.rstrip()}")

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
    from mtd_ros.wire.messages import ACTION, MessageError, decode

    topics = [t for t in topic_names(bag) if t.rsplit("/", 1)[-1] == "action" and "/shadow/" not in t]
    for msg in read_messages(bag, topics) if topics else ():
        try:
            return decode(msg.text(), ACTION)["policy"]
        except (MessageError, ValueError):
            continue
    return "policy"


def outcome_table(bags: Path | list[Path], label: str | None = None) -> str:
    """Per-task outcomes of the episodes that ended in the bag(s); ``label`` defaults to the recorded policy."""
    from mtd_ros.bag import RUN_METADATA, episode_events, metadata
    from mtd_ros.eval.evaluation import EpisodeResult, format_table, summarise

    bags = [bags] if isinstance(bags, Path) else bags
    label = label or policy_label(bags[0])
    results = [EpisodeResult(e["episode"], e["task"], e["seed"], e["outcome"], e["return"], e["length"])
               for bag in bags for e in episode_events(bag) if e["event"] == "end"]
    table = format_table({label: summarise(results)}) if results else "no episode ended"
    for bag in bags:
        run = metadata(bag, RUN_METADATA)
        foreign = int(run.get("foreign_messages", 0))
        if foreign:
            topics = ", ".join(f"{k.split(' ', 1)[1]}: {v}" for k, v in sorted(run.items())
                               if k.startswith("foreign /"))
            table += (f"\nforeign messages: {foreign} from other runs on this ROS domain were seen and ignored "
                      f"({topics}); this run {run.get('run_id')} used only its own")
    return table


def read_params_file(path: str, names: dict[str, str], workdir: Path) -> tuple[str, dict[str, dict[str, Any]]]:
    """The user's params file with its node keys renamed to this run's node names, and each role's values.

    A key whose last part is a role (``simulator``, ``/car1/decision``) is renamed
    to ``names[role]``; ``/**`` applies to every role, a role's own entry wins.
    """
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise UsageError(f"--params-file {path}: cannot read it as YAML ({type(exc).__name__}: {exc})".split("\n")[0])
    if not isinstance(doc, dict) or not all(isinstance(v, dict) for v in doc.values()):
        raise UsageError(f"--params-file {path}: expected node names mapping to ros__parameters")
    renamed, wildcard, own = {}, {}, {role: {} for role in names}
    for key, entry in doc.items():
        stem = str(key).rstrip("/")
        base = stem.rsplit("/", 1)[-1]
        params = entry.get("ros__parameters") or {}
        if base in names:
            renamed[stem[: len(stem) - len(base)] + names[base]] = entry
            own[base].update(params)
        else:
            renamed[key] = entry
            if key == "/**":
                wildcard.update(params)
    out = workdir / "params.yaml"
    out.write_text(yaml.safe_dump(renamed, sort_keys=False))
    return str(out), {role: {**wildcard, **own[role]} for role in names}


def effective(table: list, *layers: dict[str, Any], role: str) -> dict[str, Any]:
    """A node's parameter values: its declared defaults under ``layers`` (later wins), types checked."""
    values = {p.name: p.default for p in table}
    for layer in layers:
        for key, value in layer.items():
            if key not in values:
                continue
            want = type(values[key])
            ok = isinstance(value, want) and not (want is int and isinstance(value, bool)) or (
                want is float and isinstance(value, int) and not isinstance(value, bool))
            if not ok:
                kind = next(p.type_name for p in table if p.name == key)
                raise UsageError(f"{role} parameter {key}: expected {kind}, got {value!r}")
            values[key] = value
    return values


def shadow_names(driver: str, shadows: list[str]) -> dict[str, str]:
    """Name -> spec of each shadow: its policy's name, ``_2``, ``_3`` ... where it repeats (the driver's too)."""
    from mtd_ros.policies.base import PolicySpec

    taken, out = [driver], {}
    for spec in shadows:
        base = PolicySpec.parse(spec).name.replace("-", "_")
        name, n = base, 1
        while name in taken:
            n += 1
            name = f"{base}_{n}"
        taken.append(name)
        out[name] = spec
    return out


def check(args: argparse.Namespace, sim_params: dict[str, Any], decision_params: dict[str, Any],
          file_values: dict[str, dict[str, Any]]) -> tuple[dict[str, Any], dict[str, str]]:
    """Everything that can be checked before a node starts; ``UsageError`` (or ``ValueError``) says what to fix.

    Returns the simulator's effective parameters (what it will run) and the shadows by name;
    ``sim_params`` gets their names and the primary's.
    """
    from mtd_ros_nodes import decision, simulator

    from mtd_ros.policies.base import PolicySpec

    profile = PROFILES[args.profile]
    dec = effective(decision.parameters(), {"policy": profile.policy}, file_values["decision"], decision_params,
                    role="decision")
    decision.policy_spec(dec["policy"], dec["policy_params"])
    shadows = {}
    if args.shadow:
        for spec in args.shadow:
            decision.policy_spec(spec, "{}")
        primary = PolicySpec.parse(dec["policy"]).name.replace("-", "_")
        shadows = shadow_names(primary, args.shadow)
        sim_params.update(primary=primary, shadows=list(shadows))
    sim = effective(simulator.parameters(), {"episodes": profile.episodes}, file_values["simulator"], sim_params,
                    role="simulator")
    simulator.settings(sim)
    return sim, shadows


def shadow_namespace(namespace: str, name: str) -> str:
    from mtd_ros_nodes.ros_common import SHADOW_NAMESPACE

    return f"{namespace.rstrip('/')}/{SHADOW_NAMESPACE}/{name}"


def shadow_topics(shadows: dict[str, str]) -> list[str]:
    """What the recorder records with shadows: its default topics and each shadow's actions and policy info."""
    from mtd_ros_nodes.recorder import PARAMETERS
    from mtd_ros_nodes.ros_common import ACTION_TOPIC, POLICY_TOPIC, shadow_topic

    (topics,) = [p.default for p in PARAMETERS if p.name == "topics"]
    return [*topics, *(shadow_topic(name, t) for name in shadows for t in (ACTION_TOPIC, POLICY_TOPIC))]


def split_episodes(episodes: int, seed: int, pairs: int) -> list[tuple[int, int]]:
    """(episodes per task, first seed) of each pair: contiguous seed ranges that together are ``seed..``."""
    base, extra = divmod(episodes, pairs)
    out, first = [], seed
    for i in range(pairs):
        n = base + (i < extra)
        if n:
            out.append((n, first))
        first += n
    return out


EPISODE_LINE = re.compile(r"\]: episode \d+ \(\w+, seed \d+\): (arrived|crashed|timeout|decision_timeout)")


def render_hint(bag: Path) -> str:
    """The one command that draws the bag's first ended episode."""
    from mtd_ros.bag import episode_events

    ended = [e["episode"] for e in episode_events(bag) if e["event"] == "end"]
    if not ended:
        return f"no episode ended; `mtd render {bag} --episode N -o episode.gif` draws a recorded one"
    return f"see it: mtd render {bag} --episode {ended[0]} -o episode{ended[0]}.gif"


@dataclass
class Pair:
    """One simulator / decision / recorder set of a launch."""

    simulator: NodeProcess
    decision: NodeProcess
    recorder: NodeProcess
    bag: Path
    shadows: list[NodeProcess]

    @property
    def deciders(self) -> list[NodeProcess]:
        return [self.decision, *self.shadows]


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    stamp = time.strftime("%Y%m%d_%H%M%S")
    run_id = uuid.uuid4().hex[:8]
    names = {role: f"{role}_{run_id}" for role in ROLES}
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
    temp = Path(tempfile.mkdtemp(prefix="mtd_launch_"))  # parameter files, the bag of --no-record
    try:
        bag = None if args.no_record else Path(args.bag_dir) if args.bag_dir else Path("runs") / f"{args.profile}_{stamp}"
        if bag is not None and bag.exists() and (not bag.is_dir() or any(bag.iterdir())):
            raise UsageError(f"bag folder {bag} exists and is not empty: choose another --bag-dir")
        params_file, file_values = (read_params_file(args.params_file, names, temp) if args.params_file
                                    else (None, {role: {} for role in ROLES}))
        sim, shadows = check(args, sim_params, decision_params, file_values)
    except ValueError as exc:  # UsageError, PolicyError and the scenario's own checks
        shutil.rmtree(temp, ignore_errors=True)
        print(f"mtd-launch: {exc}", file=sys.stderr)
        return 2
    bag = bag or temp / "bag"
    shares = split_episodes(sim["episodes"], sim["seed"], args.pairs)
    total = sum(n for n, _ in shares) * len(sim["tasks"])
    bar = (tqdm(total=total, unit="ep", desc=f"{args.profile}, {len(shares)} pair(s)", smoothing=0.1)
           if args.profile == "collect" or len(shares) > 1 else None)

    def simulator_line(line: str) -> bool:
        """Count finished episodes on the bar (instead of printing each one)."""
        if bar is not None and EPISODE_LINE.search(line):
            with NodeProcess.lock:
                bar.update()
            return False
        return True

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"[launch] run {run_id}: nodes {', '.join(names.values())}"
          + (f", {len(shares)} pairs in namespaces {args.namespace.rstrip('/')}/pair<i>" if len(shares) > 1 else ""),
          flush=True)
    if shadows:
        print(f"[launch] shadows: {', '.join(f'{n} ({s})' for n, s in shadows.items())}, each in "
              f"{shadow_namespace(args.namespace, '<name>')}; hand the car to one while it drives: "
              f"mtd swap {next(iter(shadows))}", flush=True)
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
        if shadows:
            recorder_params["topics"] = shadow_topics(shadows)
        pair_sim = {**sim_params, **({} if one else {"episodes": episodes, "seed": seed})}
        recorder = NodeProcess(f"recorder{tag}", "recorder", recorder_params, ns, params_file, workdir=work,
                               node_name=names["recorder"])
        decision = NodeProcess(f"decision{tag}", "decision", decision_params, ns, params_file,
                               {"policy": profile.policy}, work, names["decision"])
        observations = "/".join(("", *filter(None, ns.split("/")), "mtd", "observation"))
        shadow_nodes = [
            NodeProcess(f"shadow {name}{tag}", "decision", {**shadow_params, "policy": spec},
                        shadow_namespace(ns, name), node_name=names["decision"],
                        remaps={"mtd/observation": observations})
            for name, spec in shadows.items()]
        simulator = NodeProcess(f"simulator{tag}", "simulator", pair_sim, ns, params_file,
                                {"episodes": profile.episodes}, work, names["simulator"], on_line=simulator_line)
        pairs.append(Pair(simulator, decision, recorder, pair_bag, shadow_nodes))
    failed_early = None
    gone: set[str] = set()
    while any(p.simulator.poll() is None for p in pairs) and not stop.is_set():
        for p in pairs:
            for node in (p.decision, p.recorder):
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
            break
        time.sleep(0.1)
    codes = {p.simulator.name: p.simulator.stop(30.0) for p in pairs}
    codes.update({node.name: node.stop(15.0) for p in pairs for node in p.deciders})
    codes.update({p.recorder.name: p.recorder.stop(30.0) for p in pairs})
    if bar is not None:
        bar.close()
    failed = {name: code for name, code in codes.items() if code != 0}
    try:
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
    finally:
        shutil.rmtree(temp, ignore_errors=True)
    if failed or failed_early or stop.is_set():
        detail = ", ".join(f"{n} exited with {c}" for n, c in failed.items()) or "interrupted"
        print(f"mtd-launch: {detail}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
