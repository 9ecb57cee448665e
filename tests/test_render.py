"""`mtd render`: an episode of a bag drawn to GIF / PNG / MP4 from its recorded observations alone."""

from __future__ import annotations

import numpy as np
import pytest
from bag_samples import record
from PIL import Image, ImageSequence

from mtd_ros.bag.recorded import EpisodeNotFound, id_ranges, load_episode
from mtd_ros.cli import main
from mtd_ros.views.render import (
    EGO_COLOUR,
    STRIP_GAP,
    EpisodeRenderer,
    RenderError,
    ffmpeg_executable,
    key_frames,
    render,
)
from mtd_ros.views.scene import vehicles

EGO_RGB = np.array([int(EGO_COLOUR[i : i + 2], 16) for i in (1, 3, 5)])


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    """Two episodes (left, right) driven by the rule, with teacher labels and a shadow node's actions."""
    folder = tmp_path_factory.mktemp("render") / "bag"
    return record(folder, tasks=("left", "right"), episodes=1, seed=0, teacher=True, shadow="constant:action=2")


def ego_xy(doc: dict) -> tuple[float, float]:
    ego = next(v for v in vehicles(doc) if v.ego)
    return ego.x, ego.y


def is_ego(pixel: np.ndarray) -> bool:
    return bool(np.all(np.abs(pixel[:3].astype(int) - EGO_RGB) <= 12))


def test_loading_finds_every_role_of_topic(sample):
    ep = load_episode(sample, 1)
    assert ep.task == "right" and ep.observation_topic == "/mtd/observation"
    steps = [d["step"] for d in ep.observations]
    assert steps == list(range(ep.end["length"] + 1))  # step 0 (after reset) .. the final step
    assert sorted(ep.actions) == steps[:-1] and sorted(ep.teacher) == steps[:-1]
    assert list(ep.shadows) == ["constant-speed_up"]  # labelled by the shadow node's policy name
    assert ep.outcome == ep.end["outcome"] and ep.policy == "rule"


def test_a_missing_episode_lists_the_ids_present(sample, capsys):
    with pytest.raises(EpisodeNotFound, match=r"episode 7 is not in .*episodes present: 0-1") as err:
        load_episode(sample, 7)
    assert err.value.present == [0, 1]
    assert main(["render", str(sample), "--episode", "7", "-o", str(sample.parent / "x.gif")]) == 2
    assert "episodes present: 0-1" in capsys.readouterr().err
    assert id_ranges([0, 1, 2, 5, 7, 8]) == "0-2, 5, 7-8"


def test_gif_has_one_frame_per_step_and_the_ego_where_its_position_maps(sample, tmp_path):
    ep = load_episode(sample, 1)
    out = tmp_path / "episode1.gif"
    assert main(["render", str(sample), "--episode", "1", "-o", str(out)]) == 0
    gif = Image.open(out)
    frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(gif)]
    assert len(frames) == len(ep.observations) == ep.end["length"] + 1
    mapper = EpisodeRenderer(ep)
    assert frames[0].shape[1::-1] == mapper.size
    moved = 0
    for i, doc in enumerate(ep.observations):
        col, row = mapper.pixel(*ego_xy(doc))
        assert is_ego(frames[i][row, col]), f"frame {i}: no ego at ({col}, {row})"
        # the ego is drawn nowhere near where it will be 5 steps later (once it has moved)
        later = ep.observations[min(i + 5, len(ep.observations) - 1)]
        if np.hypot(*np.subtract(ego_xy(later), ego_xy(doc))) > 8:
            col2, row2 = mapper.pixel(*ego_xy(later))
            assert not is_ego(frames[i][row2, col2])
            moved += 1
    assert moved > 0


def test_png_strip_shows_the_key_frames_side_by_side(sample, tmp_path):
    ep = load_episode(sample, 1)
    out = tmp_path / "strip.png"
    render(ep, out, frames=4, width=320)
    image = np.asarray(Image.open(out).convert("RGB"))
    mapper = EpisodeRenderer(ep, width=320)
    w, h = mapper.size
    picks = key_frames(len(ep.observations), 4)
    assert picks[0] == 0 and picks[-1] == len(ep.observations) - 1 and len(picks) == 4
    assert image.shape[:2] == (h, 4 * w + 3 * STRIP_GAP)
    for tile, index in enumerate(picks):
        col, row = mapper.pixel(*ego_xy(ep.observations[index]))
        assert is_ego(image[row, tile * (w + STRIP_GAP) + col]), f"tile {tile} (step {index})"


def test_captions_carry_action_speed_teacher_shadow_and_outcome(sample):
    ep = load_episode(sample, 1)
    renderer = EpisodeRenderer(ep)
    first, last = renderer.caption(0), renderer.caption(len(ep.observations) - 1)
    assert "step 0" in first and "rule: " in first and "m/s" in first
    assert "teacher:" in first and "shadow " in first and "not what rule did" in first  # the teacher differs
    assert f"outcome: {ep.outcome}" in last


def test_bad_outputs_say_what_to_do(sample, tmp_path, capsys):
    assert main(["render", str(sample), "--episode", "0", "-o", str(tmp_path / "x.jpg")]) == 2
    assert ".gif, .mp4, .png" in capsys.readouterr().err
    assert main(["render", str(tmp_path / "nothing"), "--episode", "0", "-o", str(tmp_path / "x.gif")]) == 2
    assert "give a bag folder" in capsys.readouterr().err
    with pytest.raises(RenderError):
        render(load_episode(sample, 0), tmp_path / "x.gif", fps=0)


@pytest.mark.skipif(ffmpeg_executable() is None, reason="no ffmpeg (pip install imageio-ffmpeg)")
def test_mp4_when_ffmpeg_is_there(sample, tmp_path):
    out = render(load_episode(sample, 1), tmp_path / "e.mp4")
    assert out.stat().st_size > 1000


def test_the_committed_sample_bag_renders(tmp_path):
    from pathlib import Path

    bag = Path(__file__).resolve().parents[1] / "bags" / "sample_expert_oracle" / "pair0"
    ep = load_episode(bag, 0)
    assert ep.teacher and ep.policy == "expert"
    out = tmp_path / "sample.gif"
    assert main(["render", str(bag), "--episode", "0", "-o", str(out)]) == 0
    frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(Image.open(out))]
    assert len(frames) == ep.end["length"] + 1
    mapper = EpisodeRenderer(ep)
    col, row = mapper.pixel(*ego_xy(ep.observations[-1]))
    assert is_ego(frames[-1][row, col])
