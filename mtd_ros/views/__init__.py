"""Looking at what happened: renders of a recorded episode, the Foxglove scene, the plots, training curves,
``mtd bag compare`` (where two decision nodes disagree) and case studies of single episodes.

May import: core, wire, sim, twin, bag, policies, planning, eval.
"""
