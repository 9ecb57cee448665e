"""Planning on futures: the rule checked on copies of the simulator (``sampled``) or on scenes rebuilt from the
observation (``imagined``, ``imagine``); the ``gpt`` policy's ``check=imagined`` plays its futures here.

May import: core, wire, sim, twin, bag, policies.
"""
