"""mtd-play: its schedule (rate, loops, topics, remaps) without a clock; --loops N delivers N passes."""

from __future__ import annotations

import itertools

import pytest
from stack_helpers import NodeRun, Probe

from mtd_ros import bag
from mtd_ros.bag import BagMessage
from mtd_ros.bag.replay import parse_remaps, schedule

T0 = 1_700_000_000 * 10**9
SECOND = 10**9


def message(topic: str, seconds: float, text: str = "") -> BagMessage:
    return BagMessage(topic, bag.STRING_TYPE, T0 + int(seconds * SECOND), 0, bag.cdr_string(text))


MESSAGES = [message("/a", 0.0, "a0"), message("/b", 1.0, "b0"), message("/a", 3.0, "a1")]


def offsets(items) -> list[float]:
    return [round(item.offset, 9) for item in items]


def test_offsets_are_the_recorded_spacing_divided_by_the_rate():
    assert offsets(schedule(lambda: MESSAGES)) == [0.0, 1.0, 3.0]
    assert offsets(schedule(lambda: MESSAGES, rate=2.0)) == [0.0, 0.5, 1.5]
    assert offsets(schedule(lambda: MESSAGES, rate=0.5)) == [0.0, 2.0, 6.0]
    assert [(i.topic, i.message) for i in schedule(lambda: MESSAGES, rate=2.0)] == [(m.topic, m) for m in MESSAGES]


def test_loops_repeat_the_sequence_with_the_offsets_continuing():
    passes = []

    def read():
        passes.append(1)
        return iter(MESSAGES)

    items = list(schedule(read, rate=2.0, loops=3))
    assert len(passes) == 3
    assert [i.message for i in items] == MESSAGES * 3
    assert [i.loop for i in items] == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert offsets(items) == [0.0, 0.5, 1.5, 1.5, 2.0, 3.0, 3.0, 3.5, 4.5]


def test_an_endless_loop_is_lazy_and_ends_on_an_empty_bag():
    items = list(itertools.islice(schedule(lambda: MESSAGES, loops=None), 7))
    assert offsets(items) == [0.0, 1.0, 3.0, 3.0, 4.0, 6.0, 6.0] and items[-1].loop == 2
    assert list(schedule(lambda: [], loops=None)) == []
    assert list(schedule(lambda: MESSAGES, loops=0)) == []


def test_topic_selection_and_remapping():
    items = list(schedule(lambda: MESSAGES, topics={"/b", "/a"}, remaps={"/a": "/x"}))
    assert [i.topic for i in items] == ["/x", "/b", "/x"]
    items = list(schedule(lambda: MESSAGES, loops=2, topics=["/b"], remaps={"/a": "/x"}))
    assert [(i.topic, i.offset, i.message.text()) for i in items] == [("/b", 0.0, "b0"), ("/b", 0.0, "b0")]
    items = list(schedule(lambda: MESSAGES[1:] + [message("/a", 5.0)], topics=["/a"]))
    assert offsets(items) == [0.0, 2.0]  # from the first selected message


def test_bad_arguments_are_refused():
    assert parse_remaps(["/a:=/x", "b:=c"]) == {"/a": "/x", "b": "c"}
    for rule in ("/a", ":=/x", "/a:="):
        with pytest.raises(ValueError, match="FROM:=TO"):
            parse_remaps([rule])
    with pytest.raises(ValueError, match="rate"):
        next(schedule(lambda: MESSAGES, rate=0.0))
    with pytest.raises(ValueError, match="loops"):
        next(schedule(lambda: MESSAGES, loops=-1))


def test_loops_n_delivers_n_passes_of_the_selected_topic(tmp_path):
    texts = [f'{{"i": {i}}}' for i in range(5)]
    with bag.BagWriter(tmp_path / "bag") as writer:
        for i, text in enumerate(texts):
            writer.write("/mtd/observation", bag.cdr_string(text), T0 + i * 10**7)
            writer.write("/mtd/episode", bag.cdr_string("{}"), T0 + i * 10**7 + 1)
    probe = Probe()
    probe.subscribe("/loop/observation", "/mtd/episode")
    player = NodeRun("player", ["-m", "mtd_ros_nodes.player", str(tmp_path / "bag"), "--loops", "3", "--rate", "5",
                                "--topics", "/mtd/observation", "--remap", "/mtd/observation:=/loop/observation",
                                "--wait-subscribers", "1"], tmp_path)
    try:
        probe.spin_until(lambda: len(probe.received["/loop/observation"]) >= 3 * len(texts), "three passes",
                         procs=(player,))
        assert player.wait() == 0, player.log()
        for _ in range(5):  # anything more would be queued here by now: the player waited for its acks
            probe.executor.spin_once(timeout_sec=0.02)
        assert probe.received["/loop/observation"] == texts * 3
        assert not probe.received["/mtd/episode"]
        assert "3 times" in player.log() and f"published {3 * len(texts)} messages" in player.log()
    finally:
        player.kill()
        probe.close()
