"""A run's outcomes read back from its bags: the per-task table the launcher prints, and the command that renders
an episode of it."""

from __future__ import annotations

from pathlib import Path


def policy_label(bag: Path) -> str:
    """The policy the decision node ran, as its first recorded action names it."""
    from mtd_ros.bag import read_messages, topic_names
    from mtd_ros.wire.messages import ACTION, MessageError, decode

    topics = [t for t in topic_names(bag) if t.rsplit("/", 1)[-1] == "action" and "/shadow/" not in t]
    for msg in read_messages(bag, topics) if topics else ():
        try:
            return decode(msg.text(), ACTION)["policy"]
        except (MessageError, ValueError):
            continue
    return "policy"


def outcome_table(bags: Path | list[Path], label: str | None = None) -> str:
    """Per-task outcomes of the episodes that ended in the bag(s); ``label`` defaults to the recorded policy."""
    from mtd_ros.bag import RUN_METADATA, episode_events, metadata
    from mtd_ros.eval.evaluation import EpisodeResult, format_table, summarise

    bags = [bags] if isinstance(bags, Path) else bags
    label = label or policy_label(bags[0])
    results = [EpisodeResult(e["episode"], e["task"], e["seed"], e["outcome"], e["return"], e["length"])
               for bag in bags for e in episode_events(bag) if e["event"] == "end"]
    table = format_table({label: summarise(results)}) if results else "no episode ended"
    for bag in bags:
        run = metadata(bag, RUN_METADATA)
        foreign = int(run.get("foreign_messages", 0))
        if foreign:
            topics = ", ".join(f"{k.split(' ', 1)[1]}: {v}" for k, v in sorted(run.items())
                               if k.startswith("foreign /"))
            table += (f"\nforeign messages: {foreign} from other runs on this ROS domain were seen and ignored "
                      f"({topics}); this run {run.get('run_id')} used only its own")
    return table


def render_hint(bag: Path) -> str:
    """The one command that draws the bag's first ended episode."""
    from mtd_ros.bag import episode_events

    ended = [e["episode"] for e in episode_events(bag) if e["event"] == "end"]
    if not ended:
        return f"no episode ended; `mtd render {bag} --episode N -o episode.gif` draws a recorded one"
    return f"see it: mtd render {bag} --episode {ended[0]} -o episode{ended[0]}.gif"
