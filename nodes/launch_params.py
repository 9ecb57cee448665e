"""mtd-launch's parameters: the profiles, the precedence of their layers (profile, params file, command line),
the nodes' command lines, and every check that can run before a node starts."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mtd_ros.core.params import UsageError
from mtd_ros_nodes.shadows import shadow_names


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


def check(args: argparse.Namespace, sim_params: dict[str, Any], decision_params: dict[str, Any],
          file_values: dict[str, dict[str, Any]]) -> tuple[dict[str, Any], dict[str, str]]:
    """Everything that can be checked before a node starts; ``UsageError`` (or ``ValueError``) says what to fix.

    Returns the simulator's effective parameters (what it will run) and the shadows by name;
    ``sim_params`` gets their names and the primary's.
    """
    from mtd_ros.policies.base import PolicySpec
    from mtd_ros_nodes import decision, simulator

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
