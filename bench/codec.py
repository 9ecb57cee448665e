"""The message path in one process: decode + validate + encode of one observation against a bare json round trip.

    .venv/bin/python bench/codec.py [--quick] [--json out.json]

The same document (a real observation of the simulator, 10 vehicles, with a
run_id) goes through ``messages.decode`` (size and depth bounds, parse, schema and
finite checks) then ``messages.encode`` (validate, serialise), and through bare
``json.loads`` then ``json.dumps``; the two alternate in rounds so that both see the
same load, and each round's time per document is the process CPU time (wall time
is printed beside it). Also shown: the decision node's whole codec path per
observation (decode and build the Observation, encode the action) and, for the
record, what jsonschema's validator alone costs on the document (the path every
document took before the compiled check).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import Row, median, write_rows  # noqa: E402
from mtd_ros.wire import messages  # noqa: E402

GOAL = 3.0


def observation_text() -> str:
    from mtd_ros.sim.simulation import Simulation

    sim = Simulation()
    sim.start(0, "left", 0)
    for _ in range(3):
        obs = sim.step(1)
    return messages.encode({**obs.to_doc(), "run_id": "0123abcd"})


def per_document(fn, text: str, n: int) -> tuple[float, float]:
    """CPU and wall seconds per call of ``fn(text)``, over ``n`` calls."""
    c0, t0 = time.process_time(), time.perf_counter()
    for _ in range(n):
        fn(text)
    return (time.process_time() - c0) / n, (time.perf_counter() - t0) / n


def ours(text: str) -> str:
    return messages.encode(messages.decode(text, messages.OBSERVATION))


def bare(text: str) -> str:
    return json.dumps(json.loads(text), allow_nan=False, separators=(",", ":"))


def node_path(text: str) -> str:
    doc, obs = messages.decode_observation(text)
    return messages.encode(messages.action_doc(obs.episode, obs.step, 1, "constant", 0.01, doc.get("run_id")))


def jsonschema_only(text: str) -> None:
    doc = json.loads(text)
    messages._check_finite(doc)
    for _ in messages._validator(messages.OBSERVATION).iter_errors(doc):
        pass


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a few rounds (a smoke test, seconds)")
    parser.add_argument("--rounds", type=int, default=None, help="alternating rounds (default 30, quick 3)")
    parser.add_argument("--json", help="write the table rows to this file")
    args = parser.parse_args(argv)
    rounds = args.rounds or (3 if args.quick else 30)
    n = 200 if args.quick else 1000
    text = observation_text()
    assert json.loads(ours(text)) == json.loads(bare(text))
    sides = {"ours": ours, "bare": bare, "node": node_path, "jsonschema": jsonschema_only}
    cpu: dict[str, list[float]] = {k: [] for k in sides}
    wall: dict[str, list[float]] = {k: [] for k in sides}
    for _ in range(rounds):
        for name, fn in sides.items():
            c, w = per_document(fn, text, n if name != "jsonschema" else max(1, n // 20))
            cpu[name].append(c * 1e6)
            wall[name].append(w * 1e6)
    us = {k: median(v) for k, v in cpu.items()}
    ratio = us["ours"] / us["bare"]
    rows = [Row("decode + validate + encode of one observation (CPU µs)", us["ours"], us["bare"], "µs", ratio,
                f"≤ {GOAL:g}x bare json", ratio <= GOAL,
                note=f"{len(text)} B document; wall µs ours {median(wall['ours']):.1f}, bare "
                     f"{median(wall['bare']):.1f}; the decision node's codec path {us['node']:.1f} µs; "
                     f"jsonschema alone (the old path) {us['jsonschema']:.0f} µs")]
    write_rows(args.json, rows, {"cpu_us": cpu, "wall_us": wall, "bytes": len(text)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
