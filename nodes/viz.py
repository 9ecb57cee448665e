"""mtd-viz: watch the stack drive, live, in Foxglove (or Lichtblick): a Foxglove WebSocket server.

    mtd-viz                                                  # ws://localhost:8765, this machine only
    mtd-viz --ros-args -p port:=9000 -p address:=0.0.0.0     # other hosts too: name the address

Subscribes to the stack's topics and hands every message to
``mtd_ros.views.live.LiveView``, which serves the 3D scene (road, lanes, vehicles with
their ids and speeds, the ego's route), the ego's frame, speed, reward and action,
every decision node's answers (shadows too: add their topics), the teacher's labels
and the episode log. In the app: "Open connection", Foxglove WebSocket,
``ws://localhost:8765``; the layout ``layouts/mtd_live.json`` shows the scene, a plot
of speed and action, and the log.

A slow or vanished viewer never holds the stack up: the server drops what a viewer
does not take, and the node subscribes best effort, so the publishers keep no
acknowledgement state for it. With ``wait_viewer:=true`` it subscribes only once a
viewer watches the scene (a simulator whose ``wait_recorders`` counts it then starts
in front of the viewer). ``mtd-launch drive --live`` serves the same view from its
recorder instead (``mtd-record -p live:=true``): no process more.
"""

from __future__ import annotations

import sys
import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from mtd_ros.core.throttle import ThrottledLog
from mtd_ros.views.live import BACKLOG, DEFAULT_HOST, DEFAULT_PORT, LiveView
from mtd_ros.wire.messages import run_id_of
from mtd_ros_nodes.recorder import PARAMETERS as RECORDER_PARAMETERS
from mtd_ros_nodes.ros_common import (
    RUN_ID_HELP,
    Param,
    StackNode,
    StartupError,
    declare,
    help_text,
    latched_qos,
    run,
)

VIEW_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)
"""best effort: the simulator's and decision nodes' writers keep no acknowledgement state for the view"""

(TOPICS,) = [p.default for p in RECORDER_PARAMETERS if p.name == "topics"]

PARAMETERS = [
    Param("topics", TOPICS, "stack topics to serve (relative names follow the namespace); add "
                            "shadow/<name>/mtd/action for a shadow decision node", str),
    Param("address", DEFAULT_HOST, "address the WebSocket server binds; another than 127.0.0.1 opens it to other "
                                   "hosts"),
    Param("port", DEFAULT_PORT, "WebSocket port (0: any free one, logged)"),
    Param("backlog", BACKLOG, "messages queued per viewer before the oldest is dropped"),
    Param("wait_viewer", False, "subscribe to the topics only once a viewer watches the scene"),
    Param("run_id", "", RUN_ID_HELP),
]


class VizNode(StackNode):
    def __init__(self) -> None:
        super().__init__("viz")
        p = declare(self, PARAMETERS)
        self.run_id = p["run_id"]
        self.topics = [self.resolve_topic_name(t) for t in p["topics"]]
        try:
            self.view = LiveView(self.topics, host=p["address"], port=p["port"], backlog=p["backlog"])
        except RuntimeError as exc:  # the port is taken, the address is not this machine's
            raise StartupError(f"cannot serve on {p['address']}:{p['port']}: {exc}") from None
        self.subs: list = []
        self.errors = ThrottledLog(self.get_logger().warning)
        self.get_logger().info(f"Foxglove WebSocket on {self.view.url} (Open connection in Foxglove or "
                               f"Lichtblick); serving {', '.join(self.topics)}")
        if p["wait_viewer"]:
            self.get_logger().info("waiting for a viewer to watch the scene")
            self.waiting = self.create_timer(0.1, self.subscribe_when_watched)
        else:
            self.subscribe()

    def subscribe(self) -> None:
        for topic in self.topics:
            qos = latched_qos() if topic.rsplit("/", 1)[-1] == "policy" else VIEW_QOS
            self.subs.append(self.create_subscription(String, topic, lambda msg, t=topic: self.on_message(t, msg),
                                                      qos))

    def subscribe_when_watched(self) -> None:
        if self.view.watched():
            self.destroy_timer(self.waiting)
            self.get_logger().info("a viewer watches the scene: subscribing")
            self.subscribe()

    def on_message(self, topic: str, msg: String) -> None:
        if self.is_foreign(run_id_of(msg.data), f"messages on {topic}"):
            return
        try:
            self.view.handle(topic, msg.data)
        except Exception as exc:  # one message the view trips on must not end the view
            self.errors("error", f"{topic}: {type(exc).__name__}: {exc}")

    def on_shutdown(self, executor) -> None:
        self.errors.flush()
        self.get_logger().info(f"served {self.view.observations} observations to viewers ({self.view.scenes} "
                               f"scenes); CPU {time.process_time():.2f} s")
        self.view.close()


def main(args: list[str] | None = None) -> int:
    return run(VizNode, args, name="viz", help=lambda: help_text("mtd-viz", __doc__, PARAMETERS))


if __name__ == "__main__":
    sys.exit(main())
