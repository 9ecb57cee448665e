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
``mtd_ros.foxglove.SceneRecorder``.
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
    POLICY_TOPIC,
    TEACHER_TOPIC,
    StackNode,
    StartupError,
    describe,
    latched_qos,
    reliable_qos,
    run,
)
from rcl_interfaces.msg import ParameterType
from std_msgs.msg import String

from mtd_ros.bag import BagError, BagWriter, WriterOptions
from mtd_ros.foxglove import SceneRecorder


def default_bag_folder() -> Path:
    return Path("runs") / time.strftime("bag_%Y%m%d_%H%M%S")


class RecorderNode(StackNode):
    def __init__(self) -> None:
        super().__init__("recorder")
        topics = self.declare_parameter("topics", [OBSERVATION_TOPIC, ACTION_TOPIC, EPISODE_TOPIC, TEACHER_TOPIC,
                                                   POLICY_TOPIC], describe(
            "topics to record (relative names follow the namespace; .../policy is taken transient local)",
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
        folder = Path(output) if output else default_bag_folder()
        try:
            self.writer = BagWriter(folder, options)
        except (BagError, OSError) as exc:
            raise StartupError(f"cannot record to {folder}: {exc}") from None
        self.folder = folder
        self.count = 0
        self.last_message = time.monotonic()
        self.subs = []
        for topic in topics:
            name = self.resolve_topic_name(topic)
            self.writer.add_topic(name)
            qos = latched_qos() if topic.rsplit("/", 1)[-1] == "policy" else reliable_qos(depth)
            self.subs.append(self.create_subscription(String, topic, partial(self.on_message, name), qos, raw=True))
        self.scene, self.scene_source = None, self.resolve_topic_name(OBSERVATION_TOPIC)
        if self.declare_parameter("scene", False, describe(
                "also write a Foxglove 3D scene (foxglove.SceneUpdate, JSON) of every observation")).value:
            scene_topic = self.declare_parameter("scene_topic", "mtd/scene", describe(
                "topic of the Foxglove scene in the bag (relative names follow the namespace)")).value
            self.scene = SceneRecorder(self.writer, self.resolve_topic_name(scene_topic))
        self.create_timer(0.1, self.writer.tick)
        self.get_logger().info(f"recording {', '.join(s.topic_name for s in self.subs)} to {folder}")

    def on_message(self, topic: str, data: bytes, info: dict) -> None:
        log_time = info.get("received_timestamp") or time.time_ns()
        self.writer.write(topic, data, log_time, info.get("source_timestamp") or log_time)
        if self.scene is not None and topic == self.scene_source:
            self.scene.observe(data, log_time)
        self.count += 1
        self.last_message = time.monotonic()

    def on_shutdown(self, executor) -> None:
        """Take what is still queued (until 0.3 s pass without a message), then finish the bag."""
        self.drain(executor, lambda: self.last_message)
        self.writer.close()
        files = ", ".join(f.path.name for f in self.writer.files)
        self.get_logger().info(f"wrote {self.count} messages to {self.folder} ({files})")


def main(args: list[str] | None = None) -> int:
    return run(RecorderNode, args, name="recorder")


if __name__ == "__main__":
    sys.exit(main())
