from mtd_ros.policies.base import Policy, PolicyError, known_policies, make_policy, needs_simulator, register

__all__ = ["Policy", "PolicyError", "known_policies", "make_policy", "needs_simulator", "register"]
