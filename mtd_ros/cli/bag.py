"""``mtd bag info / recover / scene / compare`` and ``mtd render``: look into a bag, salvage a killed one, draw it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mtd_ros import bag


def cmd_info(args: argparse.Namespace) -> int:
    print(bag.format_info(bag.info(args.bag)))
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    source = Path(args.source)
    output = Path(args.output) if args.output else source.with_name(source.stem + "_recovered.mcap")
    if output.exists() and not args.force:
        print(f"mtd bag recover: {output} exists (use --force to overwrite)", file=sys.stderr)
        return 2
    report = bag.recover(source, output)
    if report.complete:
        state = "complete source, nothing lost"
    else:
        state = f"source ends early ({report.stopped_at or 'no footer'})"
    print(f"recovered {report.messages} messages from {report.chunks} complete chunks of {source} "
          f"into {output}; {state}" + (f"; skipped {report.bad_chunks} damaged chunks" if report.bad_chunks else ""))
    return 0


def cmd_scene(args: argparse.Namespace) -> int:
    from mtd_ros.views.foxglove import add_scene

    written = add_scene(args.bag, args.output, args.topic)
    print(f"wrote {args.output} with {written} Foxglove scene messages; open it in Foxglove's 3D panel")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    import json

    from mtd_ros.views.compare import compare, format_comparison, plot_agreement

    if args.plot and not args.plot.lower().endswith(".png"):
        print(f"mtd bag compare: --plot {args.plot}: the figure is a PNG, name it *.png", file=sys.stderr)
        return 2
    result = compare(args.bag, args.topic)
    print(format_comparison(result, args.list))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result.to_json(), indent=1) + "\n")
        print(f"wrote {args.json}")
    if args.plot:
        print(f"wrote {plot_agreement(result, args.plot)}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from mtd_ros.bag.recorded import load_episode
    from mtd_ros.views.render import check_output, render

    check_output(args.output, args.fps, args.width)
    episode = load_episode(args.bag, args.episode, args.topic)
    path = render(episode, args.output, fps=args.fps, frames=args.frames, width=args.width)
    shown = "key frames" if path.suffix.lower() == ".png" else "frames"
    print(f"wrote {path}: episode {episode.episode} ({episode.task}, seed {episode.seed}, "
          f"{episode.outcome or 'unfinished'}), {len(episode.observations)} steps as {shown}")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add ``bag info`` and ``bag recover`` to the ``mtd`` command line."""
    from mtd_ros.cli.common import HelpFormatter

    parser = subparsers.add_parser("bag", help="inspect or recover MCAP bags", formatter_class=HelpFormatter)
    sub = parser.add_subparsers(dest="bag_command", required=True)
    info = sub.add_parser("info", help="topics, counts, duration, size and episodes of a bag (like ros2 bag info)",
                          formatter_class=HelpFormatter)
    info.add_argument("bag", help="a bag folder or one .mcap file")
    info.set_defaults(func=cmd_info)
    recover = sub.add_parser("recover", help="salvage every complete chunk of a killed recording into a valid bag",
                             formatter_class=HelpFormatter)
    recover.add_argument("source", help="the broken .mcap file")
    recover.add_argument("-o", "--output", help="the new .mcap file (default: <source>_recovered.mcap)")
    recover.add_argument("--force", action="store_true", help="overwrite the output if it exists")
    recover.set_defaults(func=cmd_recover)
    scene = sub.add_parser("scene", help="copy a bag and add a Foxglove 3D scene topic (foxglove.SceneUpdate)")
    scene.add_argument("bag", help="a bag folder or one .mcap file")
    scene.add_argument("-o", "--output", required=True, help="the new bag folder")
    scene.add_argument("--topic", help="observation topic, if the bag has several")
    scene.set_defaults(func=cmd_scene)
    compare = sub.add_parser("compare", help="shadow decision nodes against the driver: agreement per task, where "
                                             "they disagree, whom the teacher backs", formatter_class=HelpFormatter,
                             description="Set every shadow decision node's answers (mtd-launch drive --shadow) "
                                         "against the driving node's, step by step, hot swaps included: how often "
                                         "they agree per task, by distance to the stop line, the steps where they "
                                         "disagree (speed, distance) and which side the teacher's labels take.")
    compare.add_argument("bag", help="a bag folder or one .mcap file")
    compare.add_argument("--topic", help="observation topic, if the bag has several")
    compare.add_argument("--list", type=int, default=10, help="disagreements to list (0: none; --json has all)")
    compare.add_argument("--json", help="write the counts, the bins and every disagreement to this JSON file")
    compare.add_argument("--plot", help="write a PNG of the agreement along the approach")
    compare.set_defaults(func=cmd_compare)

    render = subparsers.add_parser(
        "render", help="draw one recorded episode top-down: .gif, .mp4 (needs ffmpeg) or a .png strip",
        description="Draw an episode of a bag from its recorded observations alone: lanes, every vehicle, "
                    "the ego (red) and its route, the action and speed of each step, teacher and shadow actions.")
    render.add_argument("bag", help="a bag folder or one .mcap file")
    render.add_argument("--episode", type=int, required=True, help="episode id (`mtd bag info BAG` lists them)")
    render.add_argument("-o", "--output", required=True, help="file to write: .gif, .mp4 or .png (key frames)")
    render.add_argument("--fps", type=float, default=2.0, help="frames per second of a .gif / .mp4 (default 2)")
    render.add_argument("--frames", type=int, default=5, help="key frames in a .png strip (default 5)")
    render.add_argument("--width", type=int, default=480, help="width of one frame in pixels (default 480)")
    render.add_argument("--topic", help="observation topic, if the bag has several (e.g. /car1/mtd/observation)")
    render.set_defaults(func=cmd_render)
