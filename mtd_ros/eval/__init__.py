"""Evaluation in-process: episodes of a policy on seeds, their outcomes, Wilson intervals and tables
(``evaluation``), the twin as its backend (``twin_eval``), and two policies compared on the same seeds
(``paired``).

May import: core, wire, sim, twin, bag, policies, planning.
"""
