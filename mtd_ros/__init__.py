"""mtd-ros: the library of the MTD-GPT decision stack. It never imports rclpy; the nodes (``mtd_ros_nodes``)
are thin adapters from ROS topics to its objects.

One subpackage per layer, bottom up; a layer imports only the layers before it in ``LAYERS`` (and itself).
``tests/test_layers.py`` enforces it and keeps the layer table of ``docs/design.md`` equal to the tree.
"""

LAYERS: tuple[tuple[str, ...], ...] = (
    ("core",),
    ("wire",),
    ("sim",),
    ("twin",),
    ("bag",),
    ("policies",),
    ("planning",),
    ("eval",),
    ("views",),
    ("data",),
    ("experts", "gpt"),
    ("research",),
    ("cli",),
)
"""The layers bottom up; the layers of one tuple stand side by side and do not import each other."""
