"""Supervising the nodes of a launch: each a child process in its own session, its output forwarded with a
prefix, stopped with SIGINT in order."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from tqdm import tqdm

from mtd_ros_nodes.launch_params import node_command


class NodeProcess:
    """One node as a child process in its own session, its output forwarded with a prefix."""

    lock = threading.Lock()
    started: list["NodeProcess"] = []
    """every node this launcher started, so that none outlives a launcher that fails"""

    def __init__(self, name: str, module: str, params: dict[str, object], namespace: str = "",
                 params_file: str | None = None, defaults: dict[str, object] | None = None,
                 workdir: Path | None = None, node_name: str | None = None,
                 on_line: Callable[[str], bool] | None = None, remaps: dict[str, str] | None = None) -> None:
        self.name = name
        self.on_line = on_line
        cmd = node_command(module, params, namespace, params_file, defaults, workdir, node_name, remaps)
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "RCUTILS_COLORIZED_OUTPUT": "0"}
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
                                     start_new_session=True, text=True, bufsize=1)
        self.thread = threading.Thread(target=self._forward, daemon=True)
        self.thread.start()
        NodeProcess.started.append(self)

    def _forward(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if self.on_line is not None and not self.on_line(line):
                continue
            with self.lock:
                tqdm.write(f"[{self.name}] {line.rstrip()}")

    def poll(self) -> int | None:
        return self.proc.poll()

    def stop(self, timeout: float) -> int:
        """SIGINT, then SIGKILL if it has not exited within ``timeout`` seconds."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                print(f"[launch] {self.name} did not stop in {timeout:g} s, killing it", flush=True)
                self.proc.kill()
                self.proc.wait()
        self.thread.join(timeout=5)
        return self.proc.returncode


@dataclass
class Pair:
    """One simulator / decision / recorder set of a launch."""

    simulator: NodeProcess | None
    decision: NodeProcess | None
    recorder: NodeProcess | None
    """None: that role runs on another host (``mtd-launch --roles``)"""
    bag: Path
    shadows: list[NodeProcess]

    @property
    def deciders(self) -> list[NodeProcess]:
        return [n for n in (self.decision, *self.shadows) if n is not None]
