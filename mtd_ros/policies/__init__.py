"""Decision makers: the one ``Policy`` protocol and its registry (``base``), the simple policies, the rules, the
clairvoyant ``oracle``, and the simulator's ``teacher``. ``expert`` and ``gpt`` register from their own layers.

May import: core, wire, sim, twin, bag.
"""

from mtd_ros.policies.base import (
    Policy,
    PolicyError,
    PolicySpec,
    check_params,
    known_policies,
    make_policy,
    needs_simulator,
    register,
    set_torch_threads,
)

__all__ = ["Policy", "PolicyError", "PolicySpec", "check_params", "known_policies", "make_policy", "needs_simulator", "register",
           "set_torch_threads"]
