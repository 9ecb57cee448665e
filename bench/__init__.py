"""Benchmarks of the stack, each a ratio against a baseline run side by side.

``python -m bench`` runs them all and prints one table (``bench/__main__.py``);
every ``bench/<name>.py`` also runs alone (``--help``). Nothing here is imported by
the library or the nodes.
"""
