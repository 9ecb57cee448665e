"""The first run through the real stack: `mtd-launch drive --scene` records a Foxglove scene and prints the
one command that renders an episode of its bag; that command works as printed."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys

from foxglove_helpers import protobuf_decoder, vehicle_entities
from PIL import Image
from stack_helpers import TIMEOUT

from mtd_ros import bag
from mtd_ros.bag.recorded import load_episode
from mtd_ros.views.foxglove import SCENE_SCHEMA, SCENE_TOPIC
from mtd_ros.views.render import EpisodeRenderer
from mtd_ros.views.scene import vehicles


def test_drive_records_a_scene_and_prints_a_render_command_that_works(tmp_path):
    folder = tmp_path / "bag"
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "drive", "--policy", "rule", "--tasks", "right",
           "--episodes", "1", "--seed", "2", "--teacher", "constant:action=1", "--scene", "--bag-dir", str(folder)]
    run = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=4 * TIMEOUT)
    assert run.returncode == 0, run.stdout + run.stderr
    hint = next(line for line in run.stdout.splitlines() if line.startswith("see it: "))
    args = shlex.split(hint[len("see it: "):])
    assert args[:2] == ["mtd", "render"] and args[2] == str(folder) and "--episode" in args

    observations = [m for m in bag.read_messages(folder, ["/mtd/observation"])]
    decode = protobuf_decoder(SCENE_SCHEMA.name, SCENE_SCHEMA.data)
    scenes = [decode(m.data) for m in bag.read_messages(folder, [SCENE_TOPIC])]
    assert len(scenes) == len(observations) > 5
    for update, obs in zip(scenes, observations):
        assert len(vehicle_entities(update)) == len(vehicles(json.loads(obs.text())))

    render = subprocess.run([sys.executable, "-m", "mtd_ros.cli", *args[1:]], cwd=tmp_path, capture_output=True,
                            text=True, timeout=TIMEOUT)
    assert render.returncode == 0, render.stderr
    gif = Image.open(tmp_path / args[args.index("-o") + 1])
    assert gif.n_frames == len(observations)
    episode = load_episode(folder, int(args[args.index("--episode") + 1]))
    assert len(episode.teacher) == len(episode.actions) == len(observations) - 1  # the simulator's teacher labels
    assert episode.teacher_name and set(episode.teacher.values()) == {1}
    assert f"teacher {episode.teacher_name}: cruise" in EpisodeRenderer(episode).caption(0)
