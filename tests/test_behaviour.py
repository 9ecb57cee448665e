"""Behaviour pinned: the shipped policies drive the same episodes, action by action, as when the file was written.

The golden file was written by the code before the [house] reorganisation; any later change that moves an
outcome or a single action of these policies fails here. ``python tests/test_behaviour.py`` rewrites it,
which is only right when a change of behaviour is meant and said.
"""

import json
import sys
from pathlib import Path

import pytest

from mtd_ros.eval.evaluation import evaluate

GOLDEN = Path(__file__).parent / "golden" / "behaviour.json"
# Tuning seeds where the shipped GPT crashes (and its check changes the drive), and plain ones.
HARD = [("left", 505), ("straight", 508), ("right", 515)]
PLAIN = [("left", 900), ("straight", 900), ("right", 900)]
CASES = {
    "rule": HARD + PLAIN,
    "rule_map": HARD + PLAIN,
    "expert": HARD + PLAIN,
    "gpt": HARD + PLAIN,
    "gpt:checkpoint=paper": HARD + PLAIN,
    "gpt:check=imagined": HARD,
}


def drive(policy: str) -> list[dict]:
    results = [r for task, seed in CASES[policy] for r in evaluate(policy, [task], episodes=1, seed=seed, progress=False)]
    return [{"task": r.task, "seed": r.seed, "outcome": r.outcome, "length": r.length, "ret": round(r.ret, 9),
             "actions": list(r.actions)} for r in results]


@pytest.mark.parametrize("policy", [pytest.param(p, marks=pytest.mark.slow) if "check" in p else p for p in CASES])
def test_policy_drives_the_pinned_episodes(policy):
    expected = json.loads(GOLDEN.read_text())[policy]
    assert drive(policy) == expected


if __name__ == "__main__":
    only = sys.argv[1:] or list(CASES)
    doc = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
    for name in only:
        doc[name] = drive(name)
        print(name, [(e["task"], e["outcome"], e["length"]) for e in doc[name]], flush=True)
    GOLDEN.write_text(json.dumps(doc, indent=1) + "\n")
