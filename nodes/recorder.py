"""mtd-record: write the stack's topics to a rosbag2-style MCAP bag.

    mtd-record --ros-args -p output:=runs/my_bag -p split_duration:=60.0

Messages are taken serialised (no re-encoding) with their receive time as the
MCAP log time and the publisher's source timestamp as the publish time. Chunks
close at ``chunk_size`` bytes or after ``max_chunk_duration`` s, so a SIGKILL
loses at most the open chunk (``mtd bag recover`` salvages the rest);
SIGINT/SIGTERM drain the queues and finish every file with its summary and index.
All topics are recorded as ``std_msgs/msg/String``, the type of every stack topic.
With ``scene:=true`` the bag also gets a Foxglove 3D scene topic (``scene_topic``,
default ``mtd/scene``): one ``foxglove.SceneUpdate`` per observation, made by
``mtd_ros.views.foxglove.SceneRecorder``.

With ``live:=true`` it also serves what it records, live, to Foxglove or Lichtblick
(``mtd_ros.views.live.LiveView``: a Foxglove WebSocket on ``live_address:live_port``,
127.0.0.1:8765 by default): the launcher's ``--live``. Riding on the recorder, which
takes every message anyway, the view adds no process and no DDS reader to the run
(``mtd-viz`` is the same view as a node of its own). With ``live_wait:=true`` the
recorder subscribes only once a viewer watches the scene, so a simulator waiting
for its recorder starts in front of the viewer.

Messages over ``max_message_size`` bytes are not recorded (logged and counted): a
peer cannot fill the disk with a few huge documents. A failed write (a full disk)
stops the recorder with an error and exit status 1, its bag finished at the last
complete chunk (valid and indexed). With ``peer_timeout`` it finishes the bag and
exits 0 once no topic has had a publisher for that long (a killed simulator).
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from functools import partial
from pathlib import Path

from std_msgs.msg import String

from mtd_ros.bag import (
    RUN_METADATA,
    BagError,
    BagWriteError,
    BagWriter,
    WriterOptions,
    string_from_cdr,
)
from mtd_ros.core.throttle import ThrottledLog
from mtd_ros.views.foxglove import SceneRecorder
from mtd_ros.views.live import DEFAULT_HOST, DEFAULT_PORT, LiveView
from mtd_ros.wire.messages import run_id_of
from mtd_ros_nodes.ros_common import (
    ACTION_TOPIC,
    EPISODE_TOPIC,
    OBSERVATION_TOPIC,
    POLICY_TOPIC,
    RUN_ID_HELP,
    SWAP_TOPIC,
    TEACHER_TOPIC,
    Param,
    StackNode,
    StartupError,
    declare,
    help_text,
    latched_qos,
    reliable_qos,
    run,
    take_queued,
)

BURST = 200
"""queued messages a callback takes at most before the executor runs again (timers, other topics)"""

PARAMETERS = [
    Param("topics", [OBSERVATION_TOPIC, ACTION_TOPIC, EPISODE_TOPIC, TEACHER_TOPIC, POLICY_TOPIC, SWAP_TOPIC],
          "topics to record (relative names follow the namespace)", str),
    Param("output", "", "bag folder to create; empty: runs/bag_<date>_<time>"),
    Param("chunk_size", 1 << 20, "close a chunk once it holds this many bytes"),
    Param("max_chunk_duration", 1.0, "close a chunk once it has been open this many seconds"),
    Param("split_size", 0, "start a new file at this many bytes (0: never)"),
    Param("split_duration", 0.0, "start a new file after this many seconds (0: never)"),
    Param("compression", "zstd", "chunk compression: zstd, lz4 or none"),
    Param("qos_depth", 1000, "depth of the reliable subscription queues"),
    Param("max_message_size", 1 << 20, "messages larger than this many bytes are not recorded (logged and counted)"),
    Param("peer_timeout", 0.0, "finish the bag and exit 0 once no recorded topic has had a publisher for this many "
                               "seconds, after having had one (the simulator is gone); 0: never, the launcher "
                               "stops the node"),
    Param("scene", False, "also write a Foxglove 3D scene (foxglove.SceneUpdate, JSON) of every observation"),
    Param("scene_topic", "mtd/scene", "topic of the Foxglove scene in the bag (relative names follow the namespace)"),
    Param("run_id", "", RUN_ID_HELP + "; the bag keeps only this run's messages and counts the others "
                                     f"in its '{RUN_METADATA}' metadata record"),
    Param("live", False, "also serve the recorded topics live: a Foxglove WebSocket (Foxglove, Lichtblick)"),
    Param("live_address", DEFAULT_HOST, "live: address to bind; another than 127.0.0.1 opens it to other hosts"),
    Param("live_port", DEFAULT_PORT, "live: WebSocket port (0: any free one, logged)"),
    Param("live_wait", False, "live: subscribe to the topics only once a viewer watches the scene"),
]


def run_of(data: bytes) -> str | None:
    """The run_id a serialised stack message names (None: none, or not a stack message at all)."""
    try:
        return run_id_of(string_from_cdr(data))
    except (BagError, ValueError):  # not a CDR string, or not UTF-8
        return None


def default_bag_folder() -> Path:
    return Path("runs") / time.strftime("bag_%Y%m%d_%H%M%S")


class RecorderNode(StackNode):
    def __init__(self) -> None:
        super().__init__("recorder")
        p = declare(self, PARAMETERS)
        topics, output, depth = p["topics"], p["output"], p["qos_depth"]
        try:
            options = WriterOptions(**{k: p[k] for k in ("chunk_size", "max_chunk_duration", "split_size",
                                                         "split_duration", "compression")})
        except BagError as exc:
            raise StartupError(str(exc)) from None
        self.run_id = p["run_id"]
        self.foreign_by_topic: Counter = Counter()
        self.max_size = p["max_message_size"]
        peer_timeout = p["peer_timeout"]
        folder = Path(output) if output else default_bag_folder()
        try:
            self.writer = BagWriter(folder, options)
        except (BagError, OSError) as exc:
            raise StartupError(f"cannot record to {folder}: {exc}") from None
        self.folder = folder
        self.count = 0
        self.oversized = ThrottledLog(self.get_logger().warning)
        """messages over max_message_size, not recorded; at most one log line a second"""
        self.last_message = time.monotonic()
        self.subs = []
        self.sub_of: dict[str, object] = {}
        names = [self.resolve_topic_name(topic) for topic in topics]
        for name in names:
            self.writer.add_topic(name)
        self.live_errors = ThrottledLog(self.get_logger().warning)
        """messages the live view failed on (the bag is not touched by it); at most one log line a second"""
        self.scene, self.scene_source = None, self.resolve_topic_name(OBSERVATION_TOPIC)
        if p["scene"]:
            self.scene = SceneRecorder(self.writer, self.resolve_topic_name(p["scene_topic"]))
        self.live = None
        if p["live"]:
            try:
                self.live = LiveView(names, host=p["live_address"], port=p["live_port"])
            except RuntimeError as exc:  # the port is taken, the address is not this machine's
                self.writer.close()
                raise StartupError(f"cannot serve live on {p['live_address']}:{p['live_port']}: {exc}") from None
            self.get_logger().info(f"live: Foxglove WebSocket on {self.live.url} (Open connection in Foxglove or "
                                   "Lichtblick)")
        self.create_timer(0.1, self.tick)
        self.finish_without_publishers(self.subs, float(peer_timeout), ", ".join(names))
        self.get_logger().info(f"recording {', '.join(names)} to {folder}")
        if self.live is not None and p["live_wait"]:
            self.get_logger().info("live: waiting for a viewer to watch the scene")

            def subscribe_when_watched() -> None:
                if self.live.watched() and not self.subs:
                    self.get_logger().info("live: a viewer watches the scene, subscribing")
                    self.subscribe(topics, depth)

            self.create_timer(0.1, subscribe_when_watched)
        else:
            self.subscribe(topics, depth)

    def subscribe(self, topics: list[str], depth: int) -> None:
        for topic in topics:
            name = self.resolve_topic_name(topic)
            qos = latched_qos() if topic.rsplit("/", 1)[-1] == "policy" else reliable_qos(depth)
            self.sub_of[name] = self.create_subscription(String, topic, partial(self.on_message, name), qos, raw=True)
            self.subs.append(self.sub_of[name])

    def on_message(self, topic: str, data: bytes, info: dict) -> None:
        """Record the message, then what else is queued on its topic (up to BURST)."""
        self.record(topic, data, info)
        sub = self.sub_of[topic]
        for _ in range(BURST):
            queued = take_queued(sub)
            if queued is None:
                return
            self.record(topic, *queued)

    def record(self, topic: str, data: bytes, info: dict) -> None:
        self.last_message = time.monotonic()
        if self.exit_code:
            return  # writing failed: the bag is finished
        if len(data) > self.max_size:
            self.oversized("oversized", f"not recorded: a message of {len(data)} bytes on {topic}, more than "
                                        f"max_message_size {self.max_size}")
            return
        if self.is_foreign(run_of(data), f"messages on {topic} (not recorded)"):
            self.foreign_by_topic[topic] += 1
            return
        log_time = info.get("received_timestamp") or time.time_ns()
        try:
            self.writer.write(topic, data, log_time, info.get("source_timestamp") or log_time)
            if self.scene is not None and topic == self.scene_source:
                self.scene.observe(data, log_time)
        except BagWriteError as exc:
            self.fail(exc)
            return
        self.count += 1
        if self.live is not None:
            try:
                self.live.handle(topic, string_from_cdr(data), log_time)
            except Exception as exc:  # whatever the view trips on, the recording goes on
                self.live_errors("live", f"live view: {type(exc).__name__}: {exc}")

    def tick(self) -> None:
        if not self.exit_code:
            try:
                self.writer.tick()
            except BagWriteError as exc:
                self.fail(exc)

    def fail(self, exc: BagWriteError) -> None:
        """Stop recording: the bag is finished at its last complete chunk."""
        self.get_logger().error(f"recording stopped: {exc}")
        self.exit_code, self.finished = 1, True

    def on_shutdown(self, executor) -> None:
        """Take what is still queued (until 0.3 s pass without a message), then finish the bag."""
        if not self.exit_code:
            self.drain(executor, lambda: self.last_message)
        run = {"run_id": self.run_id, "foreign_messages": str(self.foreign),
               **{f"foreign {topic}": str(n) for topic, n in sorted(self.foreign_by_topic.items())}}
        try:
            self.writer.close({RUN_METADATA: run} if self.run_id and not self.exit_code else None)
        except (BagError, OSError) as exc:
            self.get_logger().error(f"could not finish the bag: {exc}")
            self.exit_code = 1
        files = ", ".join(f.path.name for f in self.writer.files)
        recorded = sum(f.message_count for f in self.writer.files)
        self.oversized.flush()
        self.live_errors.flush()
        oversized = sum(self.oversized.counts.values())
        skipped = f"; {oversized} over max_message_size not recorded" if oversized else ""
        foreign = f"; left out {self.foreign} of other runs" if self.foreign else ""
        self.get_logger().info(f"wrote {recorded} messages to {self.folder} ({files}){skipped}{foreign}")
        if self.live is not None:
            self.live.close()


def main(args: list[str] | None = None) -> int:
    return run(RecorderNode, args, name="recorder", help=lambda: help_text("mtd-record", __doc__, PARAMETERS))


if __name__ == "__main__":
    sys.exit(main())
