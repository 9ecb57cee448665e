"""The recorder node: SIGKILL loses at most the open chunk; SIGTERM leaves complete, indexed, split files."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import pytest
from mcap.reader import make_reader
from stack_helpers import TIMEOUT, NodeRun, Probe

from mtd_ros import bag


def payload(i: int) -> str:
    """About the size of a real observation (10 vehicles x 6 features)."""
    return json.dumps({"i": i, "matrix": [[i + 0.123456789 * k for k in range(6)] for _ in range(10)]})


def publish_range(probe: Probe, pub, start: int, stop: int) -> None:
    for i in range(start, stop):
        probe.publish(pub, payload(i))
    probe.flush(pub)


def complete_messages(path, tmp_path) -> list[str]:
    """Messages in the complete chunks of a (possibly still open, or not yet created) file."""
    if not path.exists() or path.stat().st_size < 8:  # the recorder opens its file with the first message
        return []
    out = tmp_path / "probe_recover.mcap"
    bag.recover(path, out)
    texts = [m.text() for m in bag.read_messages(out)]
    out.unlink()
    return texts


def start_recorder(tmp_path, probe: Probe, **params) -> tuple[NodeRun, object]:
    pub = probe.publisher("/mtd/observation")
    recorder = NodeRun.node("recorder", tmp_path, {"output": str(tmp_path / "bag"), **params})
    probe.spin_until(lambda: pub.get_subscription_count() >= 1, "the recorder's subscription", procs=(recorder,))
    return recorder, pub


def test_sigkill_loses_only_the_open_chunk_and_recover_salvages_the_rest(tmp_path):
    probe = Probe()
    recorder, pub = start_recorder(tmp_path, probe, chunk_size=32 * 1024, max_chunk_duration=1.0)
    file = tmp_path / "bag" / "bag_0.mcap"
    try:
        n = 300
        publish_range(probe, pub, 0, n)
        closed: list[str] = []

        def all_closed() -> bool:
            closed[:] = complete_messages(file, tmp_path)
            return len(closed) == n

        probe.spin_until(all_closed, f"{n} messages in closed chunks (the last one closed by age)",
                         procs=(recorder,))
        publish_range(probe, pub, n, n + 5)  # these sit in the open chunk
        recorder.kill()
        with pytest.raises(bag.BagError, match="recover"):
            list(bag.read_messages(file))
        fixed = tmp_path / "fixed.mcap"
        run = subprocess.run([sys.executable, "-m", "mtd_ros.cli", "bag", "recover", str(file), "-o", str(fixed)],
                             capture_output=True, text=True, timeout=TIMEOUT)
        assert run.returncode == 0, run.stderr
        texts = [m.text() for m in bag.read_messages(fixed)]
        assert len(texts) in (n, n + 5)  # the open chunk may have aged out just before the kill
        assert texts == [payload(i) for i in range(len(texts))]
        with open(fixed, "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary.statistics.message_count == len(texts) and summary.chunk_indexes
        assert f"recovered {len(texts)} messages" in run.stdout
    finally:
        recorder.kill()
        probe.close()


def test_sigterm_finishes_complete_indexed_split_files(tmp_path):
    probe = Probe()
    recorder, pub = start_recorder(tmp_path, probe, split_size=100_000, compression="none")
    try:
        n = 400
        publish_range(probe, pub, 0, n)
        assert recorder.stop(signal.SIGTERM) == 0, recorder.log()
        files = bag.bag_files(tmp_path / "bag")
        assert len(files) >= 3 and [f.name for f in files[:2]] == ["bag_0.mcap", "bag_1.mcap"]
        total = 0
        for file in files:
            with open(file, "rb") as f:
                reader = make_reader(f)
                summary = reader.get_summary()
                assert reader.get_header().profile == "ros2"
                assert summary.chunk_indexes and all(ci.message_index_offsets for ci in summary.chunk_indexes)
                total += summary.statistics.message_count
        assert total == n
        messages = list(bag.read_messages(tmp_path / "bag"))
        assert [m.text() for m in messages] == [payload(i) for i in range(n)]
        assert all(m.publish_time <= m.log_time for m in messages)
        assert f"wrote {n} messages" in recorder.log()
    finally:
        recorder.kill()
        probe.close()
