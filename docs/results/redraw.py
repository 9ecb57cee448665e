"""Redraw docs/results/{baselines,rule,table}.png from the committed JSON files (run from the repository root)."""

import json
from mtd_ros.plots import outcome_bars
title = "100 episodes per task, seeds from 0"
base = json.load(open("docs/results/baselines.json"))["summary"]
rule = json.load(open("docs/results/rule.json"))["summary"]
outcome_bars(base, "docs/results/baselines.png", title=title)
outcome_bars(rule, "docs/results/rule.png", title=title)
outcome_bars({**base, **rule}, "docs/results/table.png", title=title)
