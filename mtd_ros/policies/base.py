"""The one Policy protocol and the registry every decision maker is found in.

A policy is reset at the start of each episode with its task and seed, then asked
for one action per observation; ``obs.reward`` is the reward of the step that led
to the observation, so a policy that needs it (return-to-go) sees it every step.
A policy may keep any per-episode state between ``reset`` calls.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, runtime_checkable

from mtd_ros.messages import Observation


@runtime_checkable
class Policy(Protocol):
    name: str

    def reset(self, task: str, seed: int) -> None: ...

    def act(self, obs: Observation) -> int: ...


class PolicyError(ValueError):
    """A policy that cannot be built as asked (unknown name, bad parameter, wrong place)."""


_REGISTRY: dict[str, Callable[..., Policy]] = {}
_NEEDS_SIMULATOR: set[str] = set()
_TAKES_SCENARIO: set[str] = set()


def register(name: str, *, needs_simulator: bool = False, takes_scenario: bool = False) -> Callable:
    """Class decorator: make a policy buildable by ``make_policy(name, ...)``.

    ``needs_simulator`` marks a policy that reads simulator state (the oracle): it
    can only be built in-process, where the evaluator hands it the env.
    ``takes_scenario`` marks one whose model of the ego depends on the scenario
    (max speed, frame time, decision period): it gets a ``scenario`` keyword, the
    ``ScenarioConfig`` the episodes run under.
    """

    def decorate(factory: Callable[..., Policy]) -> Callable[..., Policy]:
        if name in _REGISTRY:
            raise PolicyError(f"policy {name!r} is registered twice")
        _REGISTRY[name] = factory
        if needs_simulator:
            _NEEDS_SIMULATOR.add(name)
        if takes_scenario:
            _TAKES_SCENARIO.add(name)
        return factory

    return decorate


def known_policies() -> list[str]:
    _load_builtin()
    return sorted(_REGISTRY)


def needs_simulator(name: str) -> bool:
    _load_builtin()
    return name in _NEEDS_SIMULATOR


def make_policy(name: str, *, simulator: Any = None, scenario: Any = None, **params: Any) -> Policy:
    """Build a registered policy.

    ``simulator`` is the in-process env; only policies registered with
    ``needs_simulator`` take it, and they refuse to be built without it.
    ``scenario`` (a ``ScenarioConfig``) goes to the policies registered with
    ``takes_scenario`` and is ignored by the others; without it they assume the
    default scenario.
    """
    _load_builtin()
    if name not in _REGISTRY:
        raise PolicyError(f"unknown policy {name!r}; known policies: {', '.join(sorted(_REGISTRY))}")
    if name in _NEEDS_SIMULATOR:
        if simulator is None:
            raise PolicyError(
                f"policy {name!r} reads the simulator's state, so it is not deployable: "
                "it runs only in-process (mtd evaluate), never in a decision node"
            )
        params["simulator"] = simulator
    if name in _TAKES_SCENARIO and scenario is not None:
        params["scenario"] = scenario
    try:
        return _REGISTRY[name](**params)
    except TypeError as exc:
        raise PolicyError(f"policy {name!r}: bad parameters {sorted(params)}: {exc}") from None


def _load_builtin() -> None:
    """Import the modules that register the built-in policies (once)."""
    import mtd_ros.policies.oracle  # noqa: F401
    import mtd_ros.policies.rule  # noqa: F401
    import mtd_ros.policies.simple  # noqa: F401
    import mtd_ros.experts.policy  # noqa: F401
