from mtd_ros.policies.base import (
    Policy,
    PolicyError,
    check_params,
    known_policies,
    make_policy,
    needs_simulator,
    register,
)

__all__ = ["Policy", "PolicyError", "check_params", "known_policies", "make_policy", "needs_simulator", "register"]
