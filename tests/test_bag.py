"""mtd_ros.bag without ROS: round trip, chunking, splitting, info, recovery."""

from __future__ import annotations

import errno
import json

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from mtd_ros import bag
from mtd_ros.wire.messages import encode, episode_event_doc


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def obs_text(i: int) -> str:
    return json.dumps({"i": i, "matrix": [[float(i)] * 7] * 10})


def write_bag(folder, n: int, options=bag.WriterOptions(), clock=None, step_ns: int = 1_000_000):
    kwargs = {"clock": clock} if clock else {}
    with bag.BagWriter(folder, options, **kwargs) as writer:
        for i in range(n):
            t = 1_000_000_000 + i * step_ns
            writer.write("/mtd/observation", bag.cdr_string(obs_text(i)), t, t - 5)
    return writer


def test_cdr_string_round_trip():
    for text in ["", "a", "héllo", "{\"x\": 1}"]:
        assert bag.string_from_cdr(bag.cdr_string(text)) == text
    assert bag.cdr_string("hi") == b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00"
    with pytest.raises(bag.BagError):
        bag.string_from_cdr(b"\x00\x01")


def test_round_trip_is_rosbag2_layout(tmp_path):
    folder = tmp_path / "run"
    write_bag(folder, 50)
    files = bag.bag_files(folder)
    assert [f.name for f in files] == ["run_0.mcap"]
    assert "storage_identifier: mcap" in (folder / "metadata.yaml").read_text()
    msgs = list(bag.read_messages(folder))
    assert [m.text() for m in msgs] == [obs_text(i) for i in range(50)]
    assert msgs[0].log_time == 1_000_000_000 and msgs[0].publish_time == 1_000_000_000 - 5
    with open(files[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        (schema,) = summary.schemas.values()
        assert (schema.name, schema.encoding) == ("std_msgs/msg/String", "ros2msg")
        (channel,) = summary.channels.values()
        assert channel.message_encoding == "cdr" and "offered_qos_profiles" in channel.metadata
        decoded = [d.data for *_, d in reader.iter_decoded_messages()]
    assert decoded == [obs_text(i) for i in range(50)]


def test_chunks_close_by_size_and_by_time(tmp_path):
    clock = FakeClock()
    path = tmp_path / "one.mcap"
    writer = bag.McapFileWriter(path, bag.WriterOptions(chunk_size=4096, max_chunk_duration=1.0), clock)
    payload = bag.cdr_string(obs_text(0))
    empty = path.stat().st_size
    for i in range(20):
        writer.write("/t", payload, i)
    assert path.stat().st_size > empty  # 20 x 300 B passed chunk_size: a chunk was written
    writer.write("/t", payload, 100)
    size = path.stat().st_size
    writer.tick()
    assert path.stat().st_size == size  # young chunk stays open
    clock.now = 1.5
    writer.tick()
    assert path.stat().st_size > size  # old chunk closed without a new message
    writer.close()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == 21
    assert len(summary.chunk_indexes) == summary.statistics.chunk_count >= 3


def test_split_by_size_and_duration(tmp_path):
    write_bag(tmp_path / "size", 200, bag.WriterOptions(chunk_size=2048, split_size=20_000, compression="none"))
    files = bag.bag_files(tmp_path / "size")
    assert len(files) > 2 and files[1].name == "size_1.mcap"
    assert len(list(bag.read_messages(tmp_path / "size"))) == 200
    write_bag(tmp_path / "dur", 100, bag.WriterOptions(split_duration=1.0), step_ns=100_000_000)
    assert len(bag.bag_files(tmp_path / "dur")) == 10
    texts = [m.text() for m in bag.read_messages(tmp_path / "dur")]
    assert texts == [obs_text(i) for i in range(100)]


def test_info_counts_topics_and_episodes(tmp_path):
    folder = tmp_path / "ep"
    with bag.BagWriter(folder) as w:
        t = 10**9
        for i, (task, outcome) in enumerate([("left", "arrived"), ("left", "crashed"), ("right", "arrived")]):
            w.write("/mtd/episode", bag.cdr_string(encode(episode_event_doc("start", i, task, i))), t)
            w.write("/mtd/observation", bag.cdr_string("{}"), t + 1)
            end = episode_event_doc("end", i, task, i, outcome=outcome, **{"return": 1.0}, length=3)
            w.write("/mtd/episode", bag.cdr_string(encode(end)), t + 2)
            t += 10**9
        w.write("/mtd/episode", bag.cdr_string("not json"), t)
    summary = bag.info(folder)
    assert summary.message_count == 10
    assert {t.name: t.count for t in summary.topics} == {"/mtd/episode": 7, "/mtd/observation": 3}
    assert summary.episodes == {"left": {"arrived": 1, "crashed": 1}, "right": {"arrived": 1}}
    text = bag.format_info(summary)
    assert "Topic: /mtd/episode | Type: std_msgs/msg/String | Count: 7" in text
    assert "left" in text and "crashed: 1" in text


def test_recover_salvages_closed_chunks(tmp_path):
    path = tmp_path / "killed.mcap"
    writer = bag.McapFileWriter(path, bag.WriterOptions(chunk_size=1 << 20))
    payload = bag.cdr_string(obs_text(1))
    ends = []
    for i in range(100):
        writer.write("/mtd/observation", payload, i)
        if i % 10 == 9:
            before = path.stat().st_size
            writer.flush()
            ends.append((before, path.stat().st_size))
    for i in range(3):  # left in the open chunk, as by a SIGKILL
        writer.write("/mtd/observation", payload, 100 + i)
    raw = path.read_bytes()
    assert len(raw) == ends[-1][1]
    with pytest.raises(bag.BagError, match="recover"):
        list(bag.read_messages(path))
    last_chunk_middle = (ends[-1][0] + ends[-1][1]) // 2
    for cut, expected in ((len(raw), 100), (last_chunk_middle, 90), (ends[0][0] + 3, 0)):
        broken = tmp_path / f"broken{cut}.mcap"
        broken.write_bytes(raw[:cut])
        fixed = tmp_path / f"fixed{cut}.mcap"
        report = bag.recover(broken, fixed)
        assert not report.complete and report.messages == expected
        got = list(bag.read_messages(fixed))
        assert [m.log_time for m in got] == list(range(expected))
        assert all(m.data == payload for m in got)
        with open(fixed, "rb") as f:
            assert make_reader(f).get_summary().statistics.message_count == expected


def test_recover_of_a_complete_file_keeps_everything(tmp_path):
    write_bag(tmp_path / "ok", 30)
    report = bag.recover(tmp_path / "ok" / "ok_0.mcap", tmp_path / "copy.mcap")
    assert report.complete and report.messages == 30 and not report.stopped_at
    assert len(list(bag.read_messages(tmp_path / "copy.mcap"))) == 30


class FullDisk:
    """A file that takes ``room`` bytes, then fails as a full disk does (part of a write, then ENOSPC);
    deleting the writer's reserve file gives the room it held back."""

    def __init__(self, path, room: int) -> None:
        self.f = open(path, "wb", buffering=0)
        self.reserve = path.with_name(path.name + ".reserve")
        self.room = room

    def write(self, data) -> int:
        room = self.room + (0 if self.reserve.exists() else bag.WriterOptions().reserve)
        if self.f.tell() >= room:
            raise OSError(errno.ENOSPC, "No space left on device")
        return self.f.write(bytes(data[: room - self.f.tell()]))

    def __getattr__(self, name):
        return getattr(self.f, name)


def test_a_full_disk_leaves_a_valid_file_of_the_complete_chunks(tmp_path):
    path = tmp_path / "full.mcap"
    payloads = [bag.cdr_string(obs_text(i) + "x" * (i % 97)) for i in range(2000)]
    writer = bag.McapFileWriter(path, bag.WriterOptions(chunk_size=8192, compression="none"),
                                opener=lambda p: FullDisk(p, 150_000))
    written = 0
    with pytest.raises(bag.BagWriteError, match="No space left on device") as err:
        for i, payload in enumerate(payloads):
            writer.write("/mtd/observation", payload, i)
            written += 1
    assert "finished" in str(err.value) and writer.closed and writer.closed_cleanly
    assert not (tmp_path / "full.mcap.reserve").exists()
    got = list(bag.read_messages(path))  # a complete, indexed file: its summary was written
    assert 0 < len(got) < written and [m.data for m in got] == payloads[: len(got)]
    assert writer.stats.message_count == len(got)
    with pytest.raises(bag.BagWriteError, match="writing stopped"):
        writer.write("/mtd/observation", payloads[0], 0)


def test_a_bag_folder_on_a_full_disk_is_finished_with_its_metadata(tmp_path, monkeypatch):
    from mtd_ros.bag import writer as bag_writer

    folder = tmp_path / "bagdir"
    writer = bag.BagWriter(folder, bag.WriterOptions(chunk_size=4096, compression="none"))
    real = bag.McapFileWriter

    def failing(path, options, clock):
        return real(path, options, clock, opener=lambda p: FullDisk(p, 60_000))

    monkeypatch.setattr(bag_writer, "McapFileWriter", failing)
    with pytest.raises(bag.BagWriteError):
        for i in range(5000):
            writer.write("/mtd/observation", bag.cdr_string(obs_text(i)), i)
    monkeypatch.undo()
    writer.close()
    assert (folder / "metadata.yaml").exists()
    texts = [m.text() for m in bag.read_messages(folder)]
    assert texts and texts == [obs_text(i) for i in range(len(texts))]
    assert f"message_count: {len(texts)}" in (folder / "metadata.yaml").read_text()
