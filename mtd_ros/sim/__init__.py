"""The simulator: highway-env's intersection with the project's tasks and scenario (``env``), the fast road
geometry (``fast_road``), and ``Simulation``, the one stepping loop that the evaluator and the simulator node share.

May import: core, wire.
"""
