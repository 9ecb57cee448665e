"""mtd-launch's shadows: decision nodes in shadow mode, their names, namespaces and recorded topics."""

from __future__ import annotations


def shadow_names(driver: str, shadows: list[str]) -> dict[str, str]:
    """Name -> spec of each shadow: its policy's name, ``_2``, ``_3`` ... where it repeats (the driver's too)."""
    from mtd_ros.policies.base import PolicySpec

    taken, out = [driver], {}
    for spec in shadows:
        base = PolicySpec.parse(spec).name.replace("-", "_")
        name, n = base, 1
        while name in taken:
            n += 1
            name = f"{base}_{n}"
        taken.append(name)
        out[name] = spec
    return out


def shadow_namespace(namespace: str, name: str) -> str:
    from mtd_ros_nodes.ros_common import SHADOW_NAMESPACE

    return f"{namespace.rstrip('/')}/{SHADOW_NAMESPACE}/{name}"


def shadow_topics(shadows: dict[str, str]) -> list[str]:
    """What the recorder records with shadows: its default topics and each shadow's actions and policy info."""
    from mtd_ros_nodes.recorder import PARAMETERS
    from mtd_ros_nodes.ros_common import ACTION_TOPIC, POLICY_TOPIC, shadow_topic

    (topics,) = [p.default for p in PARAMETERS if p.name == "topics"]
    return [*topics, *(shadow_topic(name, t) for name in shadows for t in (ACTION_TOPIC, POLICY_TOPIC))]
