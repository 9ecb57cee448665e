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
