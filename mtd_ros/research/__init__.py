"""Experiments that were tried and not shipped, one module per experiment (like sb3-contrib beside
Stable-Baselines3). Each plugs in through the same registry (``mtd_ros.policies`` entry points) and command group
(``mtd_ros.commands``) as the core; the verdict and the figures of each are in ``docs/research/``.

May import: every layer below cli. Nothing outside research imports it.
"""
