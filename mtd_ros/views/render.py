"""Top-down pictures of a recorded episode: GIF, MP4 (with ffmpeg) or a PNG strip of key frames.

Everything drawn comes from the bag (``mtd_ros.bag.recorded``) and the static map
(``mtd_ros.views.scene``): lanes, every present vehicle as an oriented 5 m x 2 m box,
the ego in red with its task's route, and under the map the step, action, speed,
reward, teacher and shadow actions of that step. Nothing is simulated again.

    from mtd_ros.bag.recorded import load_episode
    render(load_episode("runs/drive_x", 0), "episode0.gif")
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon
from PIL import Image

from mtd_ros.bag.recorded import RecordedEpisode
from mtd_ros.core.tasks import ACTIONS
from mtd_ros.views.scene import CONTINUOUS, STRIPED, lanes, vehicles

EGO_COLOUR = "#d62828"
OTHER_COLOUR = "#3d5a80"
ROUTE_COLOUR = "#f4a261"
ROAD_COLOUR = "#bdbdbd"
GROUND_COLOUR = "#eef0e6"
VIEW = (-60.0, 60.0, -45.0, 78.0)
"""x min, x max, y min, y max of the map [m]: the junction, the ego's spawn (y = 71) and every exit"""
FORMATS = (".gif", ".mp4", ".png")
STRIP_GAP = 8
"""white pixels between the key frames of a .png strip"""


class RenderError(ValueError):
    """A picture that cannot be made as asked; the text says what to do."""


def action_label(action: int | None) -> str:
    return "-" if action is None else ACTIONS[action].replace("_", " ")


class EpisodeRenderer:
    """Draws one episode frame by frame on a fixed map, so a world point maps to the same pixel in every frame."""

    def __init__(self, episode: RecordedEpisode, width: int = 480) -> None:
        self.episode = episode
        scale = width / 480
        map_px = width * (VIEW[3] - VIEW[2]) / (VIEW[1] - VIEW[0])
        rows = 3 + bool(episode.teacher) + len(episode.shadows)  # caption lines
        height = int(round((map_px + (12 + 16 * rows) * scale) / 2)) * 2  # even: video encoders want even sizes
        self.size = (width, height)
        self.scale = scale
        self.figure = Figure(figsize=(width / 100, height / 100), dpi=100, facecolor="white")
        self.canvas = FigureCanvasAgg(self.figure)
        map_height = map_px / height
        self.ax = self.figure.add_axes((0.0, 1.0 - map_height, 1.0, map_height))
        self.info = self.figure.text(0.02, 1.0 - map_height - 6 * scale / height, "", va="top", ha="left",
                                     fontsize=8.5 * scale, family="monospace", linespacing=1.4)
        self._draw_map()
        self._dynamic: list = []

    def _draw_map(self) -> None:
        ax = self.ax
        ax.set_facecolor(GROUND_COLOUR)
        ax.set_xlim(VIEW[0], VIEW[1])
        ax.set_ylim(VIEW[3], VIEW[2])  # y grows southward in highway-env: inverted, so a left turn turns left
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        for lane in lanes():
            left, right = lane.borders
            ax.add_patch(Polygon(np.vstack([left, right[::-1]]), closed=True, color=ROAD_COLOUR, lw=0, zorder=1))
        for lane in lanes():
            for border, kind in zip(lane.borders, lane.line_types):
                if kind == STRIPED:
                    ax.plot(*border.T, color="white", lw=0.8, ls=(0, (4, 4)), zorder=2)
                elif kind >= CONTINUOUS:
                    ax.plot(*border.T, color="#555555", lw=1.0, zorder=2)
        from mtd_ros.sim.env import ego_route

        route = ego_route(self.episode.task, spacing=1.0)
        ax.plot(*route.xy.T, color=ROUTE_COLOUR, lw=3.5, alpha=0.8, solid_capstyle="round", zorder=3)
        handles = [Patch(color=EGO_COLOUR, label="ego"), Patch(color=OTHER_COLOUR, label="other vehicles"),
                   Line2D([], [], color=ROUTE_COLOUR, lw=3, label=f"ego route ({self.episode.task})")]
        # the north-east corner of the map is grass: the legend there covers no road and no car
        ax.legend(handles=handles, loc="upper right", fontsize=7.5 * self.scale, framealpha=0.9)

    def pixel(self, x: float, y: float) -> tuple[int, int]:
        """Column and row (from the top left) of the image pixel that world point (x, y) falls on."""
        px, py = self.ax.transData.transform((x, y))
        return int(px), int(self.size[1] - py)

    def caption(self, index: int) -> str:
        ep = self.episode
        doc = ep.observations[index]
        step = doc["step"]
        ego = next((v for v in vehicles(doc) if v.ego), None)
        action = ep.actions.get(step)
        chosen = None if action is None else int(action["action"])
        executed = ep.executed(index)
        policy = ep.policy or "policy"
        if chosen is None and executed is not None:  # no decision recorded: what the car did
            chosen, policy = executed, "executed"
        note = ""
        if executed is not None and executed != chosen:  # realtime: the decision came late, the fallback ran
            note = f"  (executed {action_label(executed)})"
        lines = [
            f"episode {ep.episode} | {ep.task} | seed {ep.seed} | step {step} | t = {doc.get('stamp', 0.0):.1f} s",
            f"{policy}: {action_label(chosen):<10} speed {ego.speed if ego else float('nan'):4.1f} m/s"
            f"  reward {doc.get('reward', 0.0):+.2f}{note}",
        ]
        others = []
        if ep.teacher:
            others.append((f"teacher {ep.teacher_name}".strip(), ep.teacher.get(step)))
        others += [(f"shadow {label}", steps.get(step)) for label, steps in ep.shadows.items()]
        width = max((len(name) for name, _ in others), default=0)
        for name, a in others:
            differs = a is not None and chosen is not None and a != chosen
            lines.append(f"{name + ':':<{width + 1}} {action_label(a)}" + (f"  (not what {policy} did)" if differs else ""))
        if doc.get("done") or index == len(ep.observations) - 1:
            outcome = ep.outcome or "not finished in the bag"
            ret = f" (return {ep.end['return']:.2f})" if ep.end and "return" in ep.end else ""
            lines.append(f"outcome: {outcome}{ret}")
        return "\n".join(lines)

    def frame(self, index: int) -> np.ndarray:
        """The picture of recorded step ``index`` as an RGB array (height x width x 3)."""
        for artist in self._dynamic:
            artist.remove()
        self._dynamic = []
        ax = self.ax
        doc = self.episode.observations[index]
        trail = np.array([[v.x, v.y] for d in self.episode.observations[: index + 1] for v in vehicles(d) if v.ego])
        if len(trail) > 1:
            self._dynamic += ax.plot(*trail.T, color=EGO_COLOUR, lw=1.0, alpha=0.6, zorder=4)
        for v in sorted(vehicles(doc), key=lambda v: v.ego):  # the ego last, on top
            colour = EGO_COLOUR if v.ego else OTHER_COLOUR
            box = Polygon(v.corners(), closed=True, facecolor=colour, edgecolor="black", lw=0.6,
                          zorder=6 if v.ego else 5)
            ax.add_patch(box)
            front = v.corners()[:2]
            self._dynamic += [box, *ax.plot(*front.T, color="white", lw=1.2, zorder=7)]
        self.info.set_text(self.caption(index))
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def frames(self):
        for i in range(len(self.episode.observations)):
            yield self.frame(i)


def key_frames(steps: int, count: int) -> list[int]:
    """``count`` frame indices spread evenly from the first to the last (fewer if there are fewer steps)."""
    if count < 1:
        raise RenderError("--frames must be at least 1")
    return sorted({int(round(i)) for i in np.linspace(0, steps - 1, min(count, steps))})


def ffmpeg_executable() -> str | None:
    """imageio-ffmpeg's bundled ffmpeg if installed, else matplotlib's configured one if on PATH."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        import matplotlib

        return shutil.which(matplotlib.rcParams["animation.ffmpeg_path"])


def _write_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    first = Image.fromarray(frames[0]).quantize(colors=128, dither=Image.Dither.NONE)
    images = [first] + [Image.fromarray(f).quantize(palette=first, dither=Image.Dither.NONE) for f in frames[1:]]
    durations = [int(round(1000 / fps))] * len(images)
    durations[-1] *= 3  # hold the outcome
    first.save(path, save_all=True, append_images=images[1:], duration=durations, loop=0, disposal=1)


def _write_mp4(frames: list[np.ndarray], path: Path, fps: float) -> None:
    exe = ffmpeg_executable()
    h, w, _ = frames[0].shape
    cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
           "-r", f"{fps:g}", "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", str(path)]
    done = subprocess.run(cmd, input=b"".join(f.tobytes() for f in frames), capture_output=True)
    if done.returncode != 0:
        raise RenderError(f"ffmpeg failed ({done.stderr.decode(errors='replace').strip()}); try a .gif")


def check_output(path: str | Path, fps: float = 2.0, width: int = 480) -> Path:
    """``path`` if it names a format this module writes and the options make sense, else ``RenderError``."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise RenderError(f"cannot write {path.name}: the output must end in {', '.join(FORMATS)}")
    if path.suffix.lower() == ".mp4" and ffmpeg_executable() is None:
        raise RenderError("writing .mp4 needs ffmpeg: `pip install imageio-ffmpeg` (or put ffmpeg on PATH), "
                          "or write a .gif instead")
    if fps <= 0:
        raise RenderError("--fps must be positive")
    if width < 200:
        raise RenderError("--width must be at least 200 pixels")
    return path


def render(episode: RecordedEpisode, path: str | Path, fps: float = 2.0, frames: int = 5,
           width: int = 480) -> Path:
    """Write ``episode`` to ``path``: every step as a frame (.gif, .mp4) or ``frames`` key frames side by side (.png)."""
    path = check_output(path, fps, width)
    renderer = EpisodeRenderer(episode, width)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".png":
        tiles = [renderer.frame(i) for i in key_frames(len(episode.observations), frames)]
        gap = np.full((tiles[0].shape[0], STRIP_GAP, 3), 255, dtype=np.uint8)
        strip = [part for tile in tiles for part in (tile, gap)][:-1]
        Image.fromarray(np.hstack(strip)).save(path, optimize=True)
    elif suffix == ".gif":
        _write_gif(list(renderer.frames()), path, fps)
    else:
        _write_mp4(list(renderer.frames()), path, fps)
    return path
