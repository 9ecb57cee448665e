"""Open-loop fidelity: from exported highway-env states, the twin plays the same actions the same way.

The issue's bar: positions within 1 cm and speeds within 0.01 m/s for 10 decision steps on >= 95 % of
states, the same outcome on >= 98 %. Measured: every state matches, to ~1e-8 m (docs/twin.md).
"""

import pytest

from mtd_ros.core.tasks import TASKS
from mtd_ros.twin.fidelity import open_loop


@pytest.mark.parametrize("task", TASKS)
def test_exported_states_play_the_same(task):
    report = open_loop(task, states=20, seed=7000)
    assert report.states == 20
    assert report.match_rate >= 0.95, report.mismatches
    assert report.outcome_rate >= 0.98, report.mismatches


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_two_hundred_exported_states_per_task_play_the_same(task):
    report = open_loop(task, states=200, seed=7100)
    assert report.match_rate >= 0.95, report.mismatches
    assert report.outcome_rate >= 0.98, report.mismatches
