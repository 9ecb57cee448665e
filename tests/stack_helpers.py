"""Start real node processes and talk to them from the test over real DDS (loopback).

Waits are on conditions (messages received, publishers matched, processes
exited), each with a generous timeout; never a bare sleep.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Callable

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from mtd_ros_nodes.launch_params import ros_value
from mtd_ros_nodes.ros_common import reliable_qos

TIMEOUT = 60.0


class NodeRun:
    """One node process; its stdout and stderr go to ``<dir>/<name>.log``."""

    def __init__(self, name: str, args: list[str], workdir: Path) -> None:
        self.name = name
        self.log_path = workdir / f"{name}.log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen([sys.executable, "-u", *args], stdout=self._log, stderr=subprocess.STDOUT,
                                     cwd=workdir, start_new_session=True)

    @classmethod
    def node(cls, module: str, workdir: Path, params: dict | None = None, ros_args: list[str] = (),
             name: str | None = None) -> "NodeRun":
        args = ["-m", f"mtd_ros_nodes.{module}", "--ros-args", *ros_args]
        for key, value in (params or {}).items():
            args += ["-p", f"{key}:={ros_value(value)}"]
        return cls(name or module, args, workdir)

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text()

    def wait(self, timeout: float = TIMEOUT) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"{self.name} did not exit within {timeout:g} s; log:\n{self.log()}") from None

    def stop(self, sig: int = signal.SIGINT, timeout: float = TIMEOUT) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.wait(timeout)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        self._log.close()


class Probe:
    """An rclpy node inside the test: publishes test input, collects what the nodes publish."""

    def __init__(self, name: str = "probe") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list[str]] = defaultdict(list)
        self.subs = {}

    def subscribe(self, *topics: str) -> None:
        for topic in topics:
            self.subs[topic] = self.node.create_subscription(
                String, topic, lambda msg, t=topic: self.received[t].append(msg.data), reliable_qos(1000))

    def publisher(self, topic: str):
        return self.node.create_publisher(String, topic, reliable_qos(1000))

    def docs(self, topic: str) -> list[dict]:
        return [json.loads(text) for text in self.received[topic]]

    def spin_until(self, condition: Callable[[], bool], what: str, timeout: float = TIMEOUT,
                   procs: tuple[NodeRun, ...] = ()) -> None:
        deadline = time.monotonic() + timeout
        exited = None
        while not condition():
            if exited is None:
                exited = next((p for p in procs if p.proc.poll() is not None), None)
                if exited is not None:  # what it published may still be queued here: 2 s to take it
                    deadline = min(deadline, time.monotonic() + 2.0)
            if time.monotonic() > deadline:
                if exited is not None:
                    raise AssertionError(f"{exited.name} exited ({exited.proc.returncode}) while waiting for "
                                         f"{what}:\n{exited.log()}")
                logs = "\n".join(f"--- {p.name}\n{p.log()}" for p in procs)
                raise AssertionError(f"timed out after {timeout:g} s waiting for {what}\n{logs}")
            self.executor.spin_once(timeout_sec=0.05)

    def publish(self, pub, text: str) -> None:
        pub.publish(String(data=text))

    def flush(self, pub, timeout: float = 10.0) -> None:
        assert pub.wait_for_all_acked(Duration(seconds=timeout)), f"{pub.topic_name}: not acknowledged"

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
