"""Fuzzing the running stack (a CI-sized run; the full 10,000: python -m mtd_ros_nodes.fuzz --messages 10000)."""

from __future__ import annotations

from mtd_ros_nodes.fuzz import run_fuzz


def test_a_thousand_junk_messages_kill_nothing_and_change_no_episode(tmp_path):
    # 5 episodes per task: the lockstep run must outlast the junk (2.5 s at 400 msg/s, 4 s measured on a loaded
    # machine, where 3 episodes per task once ended first) on a fast machine too
    report = run_fuzz(tmp_path, messages=1000, seed=0, rate=400.0, episodes=5, policy="rule", duration=12.0)
    assert report.passed, report.summary()
    assert sum(report.sent.values()) == 1000 and len(report.kinds) >= 20
    assert report.oversized_sent >= 1 and report.real_observations > 0
