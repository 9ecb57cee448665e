"""``sampled``: the map rule, checked at and after its commitment on futures sampled for what the car cannot see.

The clairvoyant oracle plans on exact copies of the simulator, so it knows where every
other car will turn, how it drives and which cars will spawn: labels no observation
supports. This planner keeps what the car can observe (every car's position, speed,
heading and lane) and re-draws, on each of ``futures`` copies, what it cannot: the
destination of every car still on its approach lane, every car's driving style (its
IDM parameters and target speed, drawn as the env draws them) and the random stream
that spawns new cars. It is a model-based planner that knows highway-env's driver model
and the map, not the drivers' intentions. What stays as it is, though the ego does not
observe it: the cars outside its observation, and the turn of a car in the last metres of
its approach lane (highway-env has already made the junction lane its target).

Each step the rule (``rule_map:merge_pet=1,lead_angle=60,waiting_gap=25``, the GPT's
teacher) proposes an action. Where it matters (the proposal commits the ego, so that it
could no longer stop before its line, or the ego is committed and not yet on its exit
lane: the rule keeps it able to stop until then), the proposal is played on every future,
the rule driving on for ``horizon`` decisions; if it crashes in at most ``accept`` of them
(0: none) it is taken. Otherwise every action is played on the same futures and the one
that crashes in the fewest is taken (ties: the rule's, then the faster). A realtime decision node sets
``deadline`` (when the answer is due): a failed proposal's alternatives are then played only
while they fit before it.

The futures are simulated at ``frequency`` Hz (the live env at the scenario's 15): 5 Hz is a
coarser model of the same drivers that costs about 0.6 of it per episode and drove as well
on the tuning seeds (docs/scenario.md).

It reads the simulator (``needs_simulator``), so it runs in-process only: a teacher for
labels and a measure of what sampled futures buy, not a deployable policy. Seeded from the
episode seed and step, so a run is reproducible.

    sampled:futures=3,horizon=6,frequency=15,accept=0

``imagined`` is the same check on futures rebuilt from the observation alone
(``mtd_ros.planning.imagine``: the ego and the observed cars placed on an empty copy of the map, the
hidden parts drawn as above; it lacks the cars outside the observation). It needs no
simulator, so a decision node runs it, and ``gpt:check=imagined`` runs its check on the
GPT's actions (``gpt:check=NAME`` takes any policy with a ``make_check``); ``workers=N`` plays its futures in N
processes (``FuturePool``), to the same decisions. Its defaults (``IMAGINED``) were chosen on the
tuning seeds:

    imagined:futures=6,horizon=6,frequency=5,accept=1

The variants tried and not shipped build on the hooks of ``FuturesCheck`` (``_scene``, ``seeds``, ``_tolerance``,
``_to_beat``, ``_plans``, ``_failed``) in ``mtd_ros.research``: ``sampled_switches`` (``observed``, ``remembered``,
``redraw``, ``draw``) and ``imagined_variants`` (memory, intentions, unseen cars, stratified turns, styles, stall,
patience, wait, rush, margin).
"""

from __future__ import annotations

import functools
from typing import Any, Callable

import numpy as np

from mtd_ros.planning.futures import TEACHER, FuturesCheck, Plan
from mtd_ros.planning.imagine import draw_turn, empty_template, imagine, reseed
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.policies.rule import MapRulePolicy
from mtd_ros.wire.messages import Observation


def redraw_hidden(sim: Any, seed: Any, turns: bool = True, styles: bool = True) -> Any:
    """``sim`` (a branch: a copy) with what the ego cannot observe drawn again: the destinations of the cars that
    have not yet entered the junction (``turns``), every car's driving style (``styles``) and the stream that
    spawns new cars."""
    env = sim.env.unwrapped
    rng = np.random.default_rng(seed)
    reseed(env, rng)
    for v in env.road.vehicles:
        if v is env.vehicle:
            continue
        # a car near the end of its approach lane already targets the junction lane of its turn: that is seen
        if turns and v.lane_index[0].startswith("o") and tuple(v.target_lane_index[:2]) == tuple(v.lane_index[:2]):
            draw_turn(v, rng)
        if styles:
            v.randomize_behavior()
    return sim


class RealtimeHooks:
    """What a realtime decision node sets and reads on a policy with a check (``self.check``, a ``FuturesCheck``,
    or None where it has none): ``late``, ``deadline`` and ``cut``."""

    check: FuturesCheck | None

    @property
    def late(self) -> bool:
        """Set while the answer is late already: the check is skipped."""
        return self.check is not None and self.check.late

    @late.setter
    def late(self, value: bool) -> None:
        if self.check is not None:
            self.check.late = bool(value)

    @property
    def deadline(self) -> float | None:
        """When the answer is due: the check plays alternatives only while they fit (``FuturesCheck.deadline``)."""
        return None if self.check is None else self.check.deadline

    @deadline.setter
    def deadline(self, value: float | None) -> None:
        if self.check is not None:
            self.check.deadline = value

    @property
    def cut(self) -> int:
        """Checks whose alternatives the deadline cut short."""
        return 0 if self.check is None else self.check.cut


class CheckedRule(RealtimeHooks):
    """The rule's proposal, through ``self.check`` (a ``FuturesCheck``)."""

    check: FuturesCheck

    @property
    def rule(self) -> MapRulePolicy:
        return self.check.rule

    @property
    def checked(self) -> int:
        return self.check.checked

    @property
    def overruled(self) -> int:
        return self.check.overruled

    def reset(self, task: str, seed: int) -> None:
        self.check.reset(task, seed)

    def act(self, obs: Observation) -> int:
        return self.check(obs, int(self.rule.act(obs)))


@register("sampled", needs_simulator=True, takes_scenario=True)
class SampledFuturesPolicy(CheckedRule):
    """The rule, checked on redrawn copies of the simulator; see the module docstring."""

    name = "sampled"

    def __init__(self, simulator: Any, futures: int = 3, horizon: int = 6, frequency: int = 15, accept: int = 0,
                 scenario: Any = None) -> None:
        self.simulator = simulator
        self.check = FuturesCheck(self._future, self._on_exit, futures=futures, horizon=horizon, frequency=frequency,
                                  accept=accept, scenario=scenario, name=self.name)

    def _future(self, obs: Observation, seed: list[int]) -> Any:
        """A copy of the simulator, what the ego cannot observe drawn again."""
        return redraw_hidden(self.simulator.branch(), seed)

    def _on_exit(self, obs: Observation) -> bool:
        return self.simulator.env.unwrapped.vehicle.lane_index[0].startswith("il")


IMAGINED: dict[str, Any] = {"futures": 6, "horizon": 6, "frequency": 5, "accept": 1, "workers": 1}
"""``imagined``'s defaults, chosen on the tuning seeds 500-549 (docs/scenario.md)"""
BACKENDS = ("highway", "twin")
"""where ``imagined`` plays its futures (``backend``): highway-env scenes (``imagine``), or rows of one ``TwinBatch``
(``mtd_ros.planning.imagine_twin``: every plan on every future at once, so that a check affords 64 futures)"""
IMAGINED_SETTINGS: dict[str, Any] = {**IMAGINED, "backend": BACKENDS[0]}
"""what ``imagined`` (and ``gpt:check=imagined``, as ``check_<name>``) takes: ``IMAGINED`` and ``backend``"""


@register("imagined", takes_scenario=True)
class ImaginedFuturesPolicy(CheckedRule):
    """The rule, checked on futures rebuilt from the observation (``mtd_ros.planning.imagine``): ``sampled`` that a
    decision node can run. ``SETTINGS`` and ``make_check`` are what ``gpt:check=imagined`` builds its check from
    (a subclass with its own settings is a check the GPT can be pointed at by its name)."""

    name = "imagined"
    SETTINGS: dict[str, Any] = IMAGINED_SETTINGS

    def __init__(self, futures: int = IMAGINED["futures"], horizon: int = IMAGINED["horizon"],
                 frequency: int = IMAGINED["frequency"], accept: int = IMAGINED["accept"],
                 workers: int = IMAGINED["workers"], backend: str = BACKENDS[0], scenario: Any = None) -> None:
        self.check = self.make_check(scenario, self.name, futures=futures, horizon=horizon, frequency=frequency,
                                     accept=accept, workers=workers, backend=backend)

    @staticmethod
    def make_check(scenario: Any = None, name: str = "imagined", **settings: Any) -> FuturesCheck:
        """The check, ``settings`` as ``SETTINGS`` names them (unset: their defaults)."""
        return imagined_check(scenario, name, **settings)


def imagined_check(scenario: Any = None, name: str = "imagined", **settings: Any) -> FuturesCheck:
    """A ``FuturesCheck`` on scenes rebuilt from the observation alone (what ``imagined`` and ``gpt:check=imagined``
    run); ``settings`` as ``FuturesCheck`` takes them (futures, horizon, frequency, accept), ``workers``: how
    many processes play the futures (1: this one), and ``backend`` (``BACKENDS``): ``twin`` plays them on the twin
    (``mtd_ros.planning.imagine_twin.TwinFuturesCheck``, in this process)."""
    from mtd_ros.core.scenario import ScenarioConfig

    config = scenario or ScenarioConfig()
    settings = {**IMAGINED, **settings}
    workers = int(settings.pop("workers"))
    backend = str(settings.pop("backend", BACKENDS[0]))
    if workers < 1:
        raise PolicyError(f"{name}: workers is how many processes play the futures, >= 1, got {workers}")
    if backend not in BACKENDS:
        raise PolicyError(f"{name}: backend is one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "twin":
        from mtd_ros.planning.imagine_twin import TwinFuturesCheck

        if workers != 1:
            raise PolicyError(f"{name}: backend=twin plays every future in one batch, in this process: workers=1, "
                              f"got {workers}")
        return TwinFuturesCheck(**settings, scenario=config, name=name)
    pool = FuturePool(workers, config, settings) if workers > 1 else None

    def make_future(obs: Observation, seed: list[int]) -> Any:
        return imagine(obs, seed, template(obs.task, config), config)

    check = FuturesCheck(make_future, lambda obs: check.rule.on_exit(obs.matrix, obs.task),
                         **settings, scenario=config, name=name, pool=pool)
    return check


class FuturePool:
    """Imagined futures played in ``workers`` processes, each rebuilding its scenes from the observation and a
    seed: the counts ``FuturesCheck._crashes`` gives, sooner. Each process builds its check with ``factory``
    (``imagined_check``, or another module-level function of the same signature) and ``settings``. The processes
    start at the first episode's reset (or else at the first check)."""

    def __init__(self, workers: int, config: Any, settings: dict[str, Any],
                 factory: Callable[..., FuturesCheck] | None = None) -> None:
        self.workers, self.config, self.settings = int(workers), config, dict(settings)
        self.factory = factory or imagined_check
        self.pool: Any = None
        self.warming: list[Any] = []

    def start(self, task: str) -> None:
        """The processes started, and asked to build ``task``'s map, so that the first check does not wait for
        them (a check waits, and on this machine starting them takes seconds)."""
        if self.pool is None:
            import multiprocessing
            import weakref
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(self.workers, multiprocessing.get_context("spawn"),  # a node has threads
                                            initializer=_start_worker,
                                            initargs=(self.config, self.settings, self.factory))
            weakref.finalize(self, self.pool.shutdown, cancel_futures=True)
        self.warming = [self.pool.submit(_warm, task) for _ in range(self.workers)]

    def wait(self) -> None:
        """Until the processes started by ``start`` have built their map (a benchmark times warm processes)."""
        for job in self.warming:
            job.result()

    def crashes(self, scene: Observation, seeds: list[list[int]], action: int, stop_at: int | None = None,
                hold: bool = False, shared: Any = None) -> int:
        """In how many futures of ``scene`` (one per seed) the ego crashes after ``action``; counted a batch of
        ``workers`` futures at a time up to ``stop_at``, so a count at or past it may be larger than
        ``_crashes`` gives (it still loses). ``shared``: the check's ``FuturesCheck.shared``."""
        if self.pool is None:
            self.start(scene.task)
        crashes = 0
        for first in range(0, len(seeds), self.workers):
            if stop_at is not None and crashes >= stop_at:
                break
            jobs = [(scene, seed, action, hold, shared) for seed in seeds[first:first + self.workers]]
            crashes += sum(self.pool.map(_play, jobs))
        return crashes


_WORKER: dict[str, Any] = {}
"""a pool process's check and scenario"""


def _start_worker(config: Any, settings: dict[str, Any], factory: Callable[..., FuturesCheck]) -> None:
    _WORKER.update(check=factory(config, **settings), config=config)


@functools.lru_cache(maxsize=None)
def template(task: str, config: Any) -> Any:
    """``task``'s empty intersection (``empty_template``), built once per process: ``imagine`` copies it."""
    return empty_template(task, config)


def _warm(task: str) -> None:
    template(task, _WORKER["config"])


def _play(job: tuple[Observation, list[int], int, bool, Any]) -> int:
    scene, seed, action, hold, shared = job
    check: FuturesCheck = _WORKER["check"]
    check.shared = shared
    check.rule.reset(scene.task, scene.seed)
    return check._crashes(check.build(scene, [seed]), action, hold=hold)


__all__ = ["BACKENDS", "CheckedRule", "FuturePool", "FuturesCheck", "IMAGINED", "IMAGINED_SETTINGS",
           "ImaginedFuturesPolicy", "Plan", "RealtimeHooks",
           "SampledFuturesPolicy", "TEACHER", "imagined_check", "redraw_hidden", "template"]
