"""mtd-record: write the stack's topics to a rosbag2-style MCAP bag.

    mtd-record --ros-args -p output:=runs/my_bag -p split_duration:=60.0

Messages are taken serialised (no re-encoding) with their receive time as the
MCAP log time and the publisher's source timestamp as the publish time. Chunks
close at ``chunk_size`` bytes or after ``max_chunk_duration`` s, so a SIGKILL
loses at most the open chunk (``mtd bag recover`` salvages the rest);
SIGINT/SIGTERM drain the queues and finish every file with its summary and index.
All topics are recorded as ``std_msgs/msg/String``, the type of every stack topic.

Messages over ``max_message_size`` bytes are not recorded (logged and counted): a
peer cannot fill the disk with a few huge documents. A failed write (a full disk)
stops the recorder with an error and exit status 1, its bag finished at the last
complete chunk (valid and indexed). With ``peer_timeout`` it finishes the bag and
exits 0 once no topic has had a publisher for that long (a killed simulator).
"""

from __future__ import annotations

import sys
import time
from functools import partial
from pathlib import Path

from mtd_ros_nodes.ros_common import (
    ACTION_TOPIC,
    EPISODE_TOPIC,
    OBSERVATION_TOPIC,
    StackNode,
    StartupError,
    describe,
    reliable_qos,
    run,
)
from rcl_interfaces.msg import ParameterType
from std_msgs.msg import String

from mtd_ros.bag import BagError, BagWriteError, BagWriter, WriterOptions


def default_bag_folder() -> Path:
    return Path("runs") / time.strftime("bag_%Y%m%d_%H%M%S")


class RecorderNode(StackNode):
    def __init__(self) -> None:
        super().__init__("recorder")
        topics = self.declare_parameter("topics", [OBSERVATION_TOPIC, ACTION_TOPIC, EPISODE_TOPIC], describe(
            "topics to record (relative names follow the namespace)",
            type=ParameterType.PARAMETER_STRING_ARRAY)).value
        output = self.declare_parameter("output", "", describe(
            "bag folder to create; empty: runs/bag_<date>_<time>")).value
        options = WriterOptions(
            chunk_size=self.declare_parameter("chunk_size", 1 << 20, describe(
                "close a chunk once it holds this many bytes")).value,
            max_chunk_duration=self.declare_parameter("max_chunk_duration", 1.0, describe(
                "close a chunk once it has been open this many seconds")).value,
            split_size=self.declare_parameter("split_size", 0, describe(
                "start a new file at this many bytes (0: never)")).value,
            split_duration=self.declare_parameter("split_duration", 0.0, describe(
                "start a new file after this many seconds (0: never)")).value,
            compression=self.declare_parameter("compression", "zstd", describe(
                "chunk compression: zstd, lz4 or none")).value,
        )
        depth = self.declare_parameter("qos_depth", 1000, describe("depth of the reliable subscription queues")).value
        self.max_size = self.declare_parameter("max_message_size", 1 << 20, describe(
            "messages larger than this many bytes are not recorded (logged and counted)")).value
        peer_timeout = self.declare_parameter("peer_timeout", 0.0, describe(
            "finish the bag and exit 0 once no recorded topic has had a publisher for this many seconds, "
            "after having had one (the simulator is gone); 0: never, the launcher stops the node")).value
        folder = Path(output) if output else default_bag_folder()
        try:
            self.writer = BagWriter(folder, options)
        except (BagError, OSError) as exc:
            raise StartupError(f"cannot record to {folder}: {exc}") from None
        self.folder = folder
        self.count = 0
        self.oversized = 0
        self.last_message = time.monotonic()
        self.subs = []
        for topic in topics:
            name = self.resolve_topic_name(topic)
            self.writer.add_topic(name)
            self.subs.append(self.create_subscription(String, topic, partial(self.on_message, name),
                                                      reliable_qos(depth), raw=True))
        self.create_timer(0.1, self.tick)
        self.finish_without_publishers(self.subs, float(peer_timeout), ", ".join(s.topic_name for s in self.subs))
        self.get_logger().info(f"recording {', '.join(s.topic_name for s in self.subs)} to {folder}")

    def on_message(self, topic: str, data: bytes, info: dict) -> None:
        self.last_message = time.monotonic()
        if self.exit_code:
            return  # writing failed: the bag is finished
        if len(data) > self.max_size:
            self.oversized += 1
            self.get_logger().warning(f"not recorded: a message of {len(data)} bytes on {topic}, more than "
                                      f"max_message_size {self.max_size}")
            return
        log_time = info.get("received_timestamp") or time.time_ns()
        try:
            self.writer.write(topic, data, log_time, info.get("source_timestamp") or log_time)
        except BagWriteError as exc:
            self.fail(exc)
            return
        self.count += 1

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
        try:
            self.writer.close()
        except (BagError, OSError) as exc:
            self.get_logger().error(f"could not finish the bag: {exc}")
            self.exit_code = 1
        files = ", ".join(f.path.name for f in self.writer.files)
        recorded = sum(f.message_count for f in self.writer.files)
        skipped = f"; {self.oversized} over max_message_size not recorded" if self.oversized else ""
        self.get_logger().info(f"wrote {recorded} messages to {self.folder} ({files}){skipped}")


def main(args: list[str] | None = None) -> int:
    return run(RecorderNode, args, name="recorder")


if __name__ == "__main__":
    sys.exit(main())
