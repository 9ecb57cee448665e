"""Files from elsewhere: nothing unpickles, and crafted bags, demonstrations and checkpoints fail
clearly in bounded memory (the bombs are read in a child process capped at 1 GiB of address space)."""

from __future__ import annotations

import io
import json
import re
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Schema,
    Statistics,
)

from mtd_ros import bag
from mtd_ros.experts.imitation import Demonstrations
from mtd_ros.experts.model import ExpertLoadError, load
from mtd_ros.wire.untrusted import UntrustedFileError, check_safetensors, read_json

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "mtd_ros" / "experts" / "shipped"


def test_nothing_unpickles():
    """No pickle, no torch.load without weights_only, no SB3 .load (cloudpickle), no np.load with pickles."""
    bad = re.compile(r"^\s*(import (c?pickle|cloudpickle|dill|marshal|shelve)|from (c?pickle|cloudpickle|dill) )"
                     r"|allow_pickle\s*=\s*True|torch\.load\((?![^)]*weights_only\s*=\s*True)"
                     r"|\b(PPO|DQN|cls|BaseAlgorithm)\.load\(|\bpickle\.loads?\(", re.M)
    hits = []
    for folder in ("mtd_ros", "nodes", "bench"):
        for path in (ROOT / folder).rglob("*.py"):
            for match in bad.finditer(path.read_text()):
                hits.append(f"{path.relative_to(ROOT)}: {match.group(0).strip()}")
    assert not hits, hits
    for path in (ROOT / "mtd_ros").rglob("*.py"):
        for call in re.findall(r"np\.load\([^)]*\)", path.read_text()):
            assert "allow_pickle=False" in call, f"{path}: {call}"


# ---- bags ---------------------------------------------------------------------


def crafted_mcap(path: Path, chunk_data: bytes, compression: str, uncompressed_size: int,
                 chunk_length_claim: int | None = None) -> None:
    """An MCAP file with one chunk of the given (possibly lying) content, and a summary indexing it."""
    b = RecordBuilder()
    out = io.BytesIO()
    out.write(b"\x89MCAP0\r\n")
    Header(profile="ros2", library="crafted").write(b)
    Schema(id=1, name="std_msgs/msg/String", encoding="ros2msg", data=b"string data\n").write(b)
    Channel(id=1, topic="/mtd/observation", message_encoding="cdr", schema_id=1, metadata={}).write(b)
    out.write(b.end())
    chunk = Chunk(message_start_time=0, message_end_time=0, uncompressed_size=uncompressed_size, uncompressed_crc=0,
                  compression=compression, data=chunk_data)
    start = out.tell()
    chunk.write(b)
    length = b.count
    out.write(b.end())
    DataEnd(0).write(b)
    out.write(b.end())
    summary_start = out.tell()
    Schema(id=1, name="std_msgs/msg/String", encoding="ros2msg", data=b"string data\n").write(b)
    Channel(id=1, topic="/mtd/observation", message_encoding="cdr", schema_id=1, metadata={}).write(b)
    Statistics(message_count=1, schema_count=1, channel_count=1, attachment_count=0, metadata_count=0,
               chunk_count=1, message_start_time=0, message_end_time=0, channel_message_counts={1: 1}).write(b)
    ChunkIndex(message_start_time=0, message_end_time=0, chunk_start_offset=start,
               chunk_length=chunk_length_claim or length, message_index_offsets={}, message_index_length=0,
               compression=compression, compressed_size=len(chunk_data), uncompressed_size=uncompressed_size).write(b)
    out.write(b.end())
    Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0).write(b)
    out.write(b.end())
    out.write(b"\x89MCAP0\r\n")
    path.write_bytes(out.getvalue())


def one_message_chunk() -> bytes:
    b = RecordBuilder()
    Message(channel_id=1, sequence=1, log_time=0, publish_time=0, data=bag.cdr_string("{}")).write(b)
    return b.end()


def zstd_zeros(size: int) -> bytes:
    out = io.BytesIO()
    with zstandard.ZstdCompressor().stream_writer(out, closefd=False, size=size) as w:
        block = bytes(1 << 20)
        for _ in range(size >> 20):
            w.write(block)
    return out.getvalue()


def read_capped(path: Path, code: str = "list(bag.read_messages(sys.argv[1]))") -> subprocess.CompletedProcess:
    """``code`` on ``path`` in a child capped at 1 GiB of address space (~150 MiB used after imports):
    an allocation of what the file claims would fail there."""
    script = ("import resource, sys\nfrom mtd_ros import bag\n"
              "resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))\n"
              f"try:\n    {code}\nexcept (ValueError, bag.BagError) as exc:\n    print('REFUSED', exc)\n")
    return subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def bomb() -> bytes:
    return zstd_zeros(2 << 30)


def test_the_crafted_bag_helper_makes_a_readable_bag(tmp_path):
    data = one_message_chunk()
    crafted_mcap(tmp_path / "ok.mcap", data, "", len(data))
    assert [m.text() for m in bag.read_messages(tmp_path / "ok.mcap")] == ["{}"]


@pytest.mark.parametrize("lie", [False, True])
def test_a_compression_bomb_is_refused_in_bounded_memory(tmp_path, lie, bomb):
    """2 GiB of zeros in a 64 KiB zstd frame whose header says so (zstandard.decompress would allocate it)."""
    path = tmp_path / "bomb.mcap"
    crafted_mcap(path, bomb, "zstd", 1000 if lie else 2 << 30)
    run = read_capped(path)
    assert "REFUSED" in run.stdout, run.stdout + run.stderr
    assert ("decompresses to more than" if lie else "a reader accepts") in run.stdout
    report = bag.recover(path, tmp_path / "fixed.mcap")  # recover skips such a chunk, and says so
    assert report.bad_chunks == 1 and report.messages == 0


def test_huge_declared_sizes_and_truncation_are_refused(tmp_path):
    data = one_message_chunk()
    path = tmp_path / "liar.mcap"
    crafted_mcap(path, data, "", len(data), chunk_length_claim=1 << 40)
    with pytest.raises(bag.BagError, match="outside the file"):
        list(bag.read_messages(path))
    good = tmp_path / "good"
    with bag.BagWriter(good) as w:
        for i in range(200):
            w.write("/mtd/observation", bag.cdr_string(json.dumps({"i": i})), i)
    raw = bag.bag_files(good)[0].read_bytes()
    for cut in (10, len(raw) // 2, len(raw) - 5):
        broken = tmp_path / f"cut{cut}.mcap"
        broken.write_bytes(raw[:cut])
        with pytest.raises(bag.BagError, match="recover"):
            list(bag.read_messages(broken))
    huge_record = tmp_path / "record.mcap"  # a record claiming 2^60 bytes right after the magic
    huge_record.write_bytes(b"\x89MCAP0\r\n" + struct.pack("<BQ", 0x01, 1 << 60) + b"x" * 100)
    report = bag.recover(huge_record, tmp_path / "r.mcap")
    assert report.messages == 0 and report.stopped_at


# ---- demonstrations (.npz) ------------------------------------------------------


def demos_file(tmp_path: Path, **arrays) -> Path:
    base = {"obs": np.zeros((4, 10, 6)), "actions": np.array([0, 1, 2, 1]), "rewards": np.zeros(4),
            "episode_ends": np.array([2, 4]),
            "meta": np.array(json.dumps({"format": "mtd_ros/Demonstrations/1", "task": "left"}))}
    path = tmp_path / "demos.npz"
    np.savez(path, **{**base, **arrays})
    return path


def test_a_good_demonstrations_file_loads(tmp_path):
    assert Demonstrations.load(demos_file(tmp_path)).steps == 4


@pytest.mark.parametrize("arrays, reason", [
    ({"obs": np.array([{"a": 1}] * 4, dtype=object)}, "Python objects"),
    ({"actions": np.array(["0", "1", "2", "1"])}, "no place"),
    ({"actions": np.array([0, 1, 7, 1])}, "actions outside"),
    ({"episode_ends": np.array([3, 2])}, "inconsistent"),
    ({"rewards": np.array([0.0, np.nan, 0, 0])}, "non-finite"),
    ({"extra": np.zeros(3)}, "no place"),
])
def test_crafted_demonstrations_are_refused_clearly(tmp_path, arrays, reason):
    path = demos_file(tmp_path, **arrays) if "obs" not in arrays or arrays["obs"].dtype != object else None
    if path is None:  # np.savez pickles object arrays: exactly what must never be loaded
        path = tmp_path / "pickled.npz"
        np.savez(path, obs=arrays["obs"], allow_pickle=True)
    with pytest.raises(ValueError, match=reason):
        Demonstrations.load(path)


def test_demonstrations_bombs_and_truncation_fail_in_bounded_memory(tmp_path):
    shape = tmp_path / "shape.npz"  # an .npy header claiming 10^12 x 10 x 6 floats in a few bytes
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**12, 10, 6)})
    with zipfile.ZipFile(shape, "w") as z:
        z.writestr("obs.npy", b"\x93NUMPY\x01\x00" + header.getvalue()[8:] + b"\x00" * 64)
    with pytest.raises(ValueError, match="declares float64"):
        Demonstrations.load(shape)
    bomb = tmp_path / "bomb.npz"  # 64 MiB of zeros, deflated to ~64 KiB: refused by its declared size, unread
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as z, z.open("obs.npy", "w") as f:
        head = io.BytesIO()
        np.lib.format.write_array_header_1_0(head, {"descr": "<f8", "fortran_order": False, "shape": (8 << 20,)})
        f.write(b"\x93NUMPY\x01\x00" + head.getvalue()[8:])
        block = bytes(1 << 20)
        for _ in range(64):
            f.write(block)
    with pytest.raises(ValueError, match="more than the"):
        Demonstrations.load(bomb, max_bytes=16 << 20)
    good = demos_file(tmp_path).read_bytes()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good[: len(good) // 2])
    with pytest.raises(ValueError, match="not a demonstrations file"):
        Demonstrations.load(truncated)


# ---- checkpoints (safetensors + JSON) -------------------------------------------


def copy_expert(tmp_path: Path) -> tuple[Path, Path]:
    config, weights = tmp_path / "left.json", tmp_path / "left.safetensors"
    config.write_bytes((SHIPPED / "left.json").read_bytes())
    weights.write_bytes((SHIPPED / "left.safetensors").read_bytes())
    return config, weights


def test_crafted_checkpoint_configs_are_refused_clearly(tmp_path):
    config, _ = copy_expert(tmp_path)
    good = json.loads(config.read_text())
    load(config, task="left")
    cases = {
        "nested deeper": "[" * 5000 + "]" * 5000,
        "non-finite": json.dumps(good).replace('"n_actions": 3', '"n_actions": NaN'),
        "architecture": json.dumps({**good, "architecture": {**good["architecture"],
                                                             "net_arch": {"pi": [10**7], "vf": [64]}}}),
        "broken expert config": json.dumps({k: v for k, v in good.items() if k != "n_actions"}),
        "not valid JSON": json.dumps(good)[:-10],
        "more than the": json.dumps(good) + " " * (5 << 20),
    }
    for reason, text in cases.items():
        config.write_text(text)
        with pytest.raises(ExpertLoadError, match=reason):
            load(config, task="left")


def test_crafted_weights_are_refused_clearly(tmp_path):
    config, weights = copy_expert(tmp_path)
    raw = (SHIPPED / "left.safetensors").read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    name = next(k for k in header if k != "__metadata__")

    def with_header(h: dict, tail: bytes | None = None) -> bytes:
        text = json.dumps(h).encode()
        return struct.pack("<Q", len(text)) + text + (raw[8 + n :] if tail is None else tail)

    lying = dict(header)
    lying[name] = {**header[name], "data_offsets": [0, 10**12]}
    cases = {
        "truncated": raw[:5],
        "header in a": struct.pack("<Q", 1 << 60) + raw[8:],
        "claims bytes": with_header(lying),
        "dtype": with_header({**header, name: {**header[name], "dtype": "F8_E5M2"}}),
        "missing": with_header({k: v for k, v in header.items() if k != name}),
    }
    for reason, data in cases.items():
        weights.write_bytes(data)
        with pytest.raises(ExpertLoadError, match=reason):
            load(config, task="left")


def test_untrusted_helpers_refuse_what_they_do_not_understand(tmp_path):
    path = tmp_path / "x.json"
    path.write_text('{"a": Infinity}')
    with pytest.raises(UntrustedFileError, match="non-finite"):
        read_json(path)
    path.write_bytes(struct.pack("<Q", 2) + b"[]")
    with pytest.raises(UntrustedFileError, match="not a JSON object"):
        check_safetensors(path, 1 << 20)
