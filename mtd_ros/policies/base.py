"""The one Policy protocol and the registry every decision maker is found in.

A policy is reset at the start of each episode with its task and seed, then asked
for one action per observation; ``obs.reward`` is the reward of the step that led
to the observation, so a policy that needs it (return-to-go) sees it every step.
A policy may keep any per-episode state between ``reset`` calls.

Optional hook: a policy may define ``observe_executed(action: int) -> None``. A host
that executes another action than the one ``act`` returned (a realtime fallback
when the decision came late) calls it before the next ``act``, so that a policy
whose context holds the executed actions (``gpt``) sees what the car really did.
Without the call, the action ``act`` returned counts as executed (lockstep).
Optional hook ``prepare() -> None``: work for the next decision that needs no new
observation (``gpt``: the keys and values of a window that will slide). A host
calls it after sending the action, so that the work is off the decision's
latency (``mtd-decide`` does); a policy must give the same actions without it.

Where policies come from: the entry points of group ``mtd_ros.policies``
(``name = "module:Class"`` or ``name = "module"`` in a package's pyproject), this
package's and any other installed one's. The registry imports a policy's module
only when that policy is first built or asked about; the module registers its
class with ``@register(name)`` (an entry point naming a class that is not
registered is registered under the entry point's name).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from typing import TYPE_CHECKING, Any, Callable, Protocol, runtime_checkable

from mtd_ros.core.params import parse_assignments
from mtd_ros.wire.messages import Observation

if TYPE_CHECKING:
    from mtd_ros.sim.simulation import Simulation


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


ENTRY_POINT_GROUP = "mtd_ros.policies"


def _entry_points() -> dict[str, EntryPoint]:
    found: dict[str, EntryPoint] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)
    return found


def _ensure_loaded(name: str) -> None:
    """Import the module behind policy ``name`` (once); raises PolicyError if there is none."""
    if name in _REGISTRY:
        return
    eps = _entry_points()
    if name not in eps:
        known = sorted(set(_REGISTRY) | set(eps))
        hint = "" if eps else (" (no policies found at all: the package's entry points are missing; "
                               "reinstall it with `pip install -e .`)")
        raise PolicyError(f"unknown policy {name!r}; known policies: {', '.join(known)}{hint}")
    try:
        loaded = eps[name].load()
    except Exception as exc:  # an import error of a third-party module, say what and where
        raise PolicyError(f"policy {name!r}: its module {eps[name].value!r} (entry point group "
                          f"{ENTRY_POINT_GROUP!r}) failed to import: {type(exc).__name__}: {exc}") from exc
    if name not in _REGISTRY:
        if not callable(loaded):  # a module path whose module registered nothing under this name
            raise PolicyError(f"policy {name!r}: entry point {eps[name].value!r} names no policy class and its "
                              f"module registers none under {name!r} (use @register({name!r}))")
        register(name, needs_simulator=bool(getattr(loaded, "needs_simulator", False)))(loaded)


def known_policies() -> list[str]:
    return sorted(set(_REGISTRY) | set(_entry_points()))


def needs_simulator(name: str) -> bool:
    _ensure_loaded(name)
    return name in _NEEDS_SIMULATOR


def make_policy(name: str, *, simulator: Any = None, scenario: Any = None, **params: Any) -> Policy:
    """Build a registered policy.

    ``simulator`` is the in-process env; only policies registered with
    ``needs_simulator`` take it, and they refuse to be built without it.
    ``scenario`` (a ``ScenarioConfig``) goes to the policies registered with
    ``takes_scenario`` and is ignored by the others; without it they assume the
    default scenario.
    """
    factory = _factory(name)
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
        return factory(**params)
    except TypeError as exc:
        raise PolicyError(f"policy {name!r}: bad parameters {sorted(params)}: {exc}") from None


def check_params(name: str, params: dict[str, Any]) -> None:
    """A registered policy whose factory takes these keywords, checked without building it (their values are
    the factory's to check)."""
    try:
        inspect.signature(_factory(name)).bind_partial(**params)
    except TypeError as exc:
        raise PolicyError(f"policy {name!r}: {exc}; it takes {_takes(name)}") from None


def _takes(name: str) -> str:
    names = [p for p in inspect.signature(_REGISTRY[name]).parameters if p != "simulator"]
    return ", ".join(names) or "no parameters"


def _factory(name: str) -> Callable[..., Policy]:
    _ensure_loaded(name)
    return _REGISTRY[name]


def policy_factory(name: str) -> Callable[..., Policy]:
    """What ``make_policy(name)`` calls (a policy class, mostly), for a host that reads its class attributes: the
    GPT's ``check=NAME`` takes a check from a policy that has one (``make_check``)."""
    return _factory(name)


@dataclass(frozen=True)
class PolicySpec:
    """A policy name with its parameters, as written on the command line: ``name:key=value,...``."""

    name: str
    params: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str) -> "PolicySpec":
        name, _, rest = text.partition(":")
        return cls(name, parse_assignments(filter(None, rest.split(",")), f"policy parameter in {text!r}"))

    @property
    def label(self) -> str:
        return self.name + "".join(f":{k}={v}" for k, v in sorted(self.params.items()))

    def build(self, sim: "Simulation") -> Policy:
        """The policy for episodes of ``sim``: it gets the scenario they run under (and the env, if it needs it)."""
        if needs_simulator(self.name):
            return make_policy(self.name, simulator=sim, scenario=sim.config, **self.params)
        return make_policy(self.name, scenario=sim.config, **self.params)


def set_torch_threads(threads: int) -> None:
    """Small networks run fastest on one thread, and workers must not oversubscribe the cores."""
    try:
        import torch

        torch.set_num_threads(max(1, int(threads)))
    except ImportError:
        pass
