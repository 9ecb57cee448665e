"""Evaluation in-process: episodes of a policy on seeds, their outcomes, Wilson intervals and tables
(``evaluation``), and two policies compared on the same seeds (``paired``).

May import: core, wire, sim, twin, bag, policies, planning.
"""
