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
that crashes in the fewest is taken (ties: the rule's, then the faster). ``stall=true``
also counts as failed a future in which the ego stands inside the junction at the end;
``patience=T`` holds out for a safe go until the episode's second T: before it a proposal must crash in no
future, and the waiting plan (``wait``) is weighed; from T on ``accept`` applies and waiting is no longer
weighed, a tolerance of risk that grows as the episode's time runs out; ``wait=true`` weighs, beside
each action, one plan: slowing down throughout the horizon (``wait=junction``: only once the ego is past
its line, where standing is a choice between being struck and letting the car by); ``rush=true`` another: speeding up
throughout (through the junction without the rule's second thoughts); ``margin=N``: another action
replaces a failed proposal only if it crashes in more than N fewer futures (0: in fewer). A realtime decision node sets
``deadline`` (when the answer is due): a failed proposal's alternatives are then played only
while they fit before it.

The futures are simulated at ``frequency`` Hz (the live env at the scenario's 15): 5 Hz is a
coarser model of the same drivers that costs about 0.6 of it per episode and drove as well
on the tuning seeds (docs/scenario.md).

It reads the simulator (``needs_simulator``), so it runs in-process only: a teacher for
labels and a measure of what sampled futures buy, not a deployable policy. Seeded from the
episode seed and step, so a run is reproducible; ``draw`` picks another set of futures for the
same states (``mtd dataset relabel --teacher sampled:draw=1`` on its drives: how often a
decision repeats). ``observed=true`` removes from its copies the cars the observation does not
hold; ``remembered=true`` keeps, beside those, every car observed earlier in the episode, where it
really is: what a perfect tracker would know (docs/scenario.md, "A perfect tracker");
``redraw=false`` draws nothing again, so that every future is the real one: the check against
the truth, what its way of deciding is worth where nothing is hidden; ``redraw=turns`` or
``redraw=styles`` draws only the cars' turns or only their styles again.

    sampled:futures=3,horizon=6,frequency=15,draw=0,accept=0

``imagined`` is the same check on futures rebuilt from the observation alone
(``mtd_ros.planning.imagine``: the ego and the observed cars placed on an empty copy of the map, the
hidden parts drawn as above; it lacks the cars outside the observation). It needs no
simulator, so a decision node runs it, and ``gpt:check=imagined`` runs its check on the
GPT's actions. ``memory=T`` keeps in its scenes, for up to T seconds, the cars that left a
full observation (``mtd_ros.planning.memory``), moved on as ``motion`` says (``constant`` or
``simulated``); ``unseen=D`` adds cars at D per metre where a full observation cannot
vouch for the road (``mtd_ros.planning.imagine.add_unseen``); ``stratify=true`` stratifies the approaching cars' turns
over the step's futures, so that each turn of each car is played equally often (``mtd_ros.planning.imagine.stratified_turns``);
``styles=true`` draws each car's style among those its
seen speed fits; ``intentions=true`` draws each car's style and turn from a belief inferred
from how it has moved so far (``mtd_ros.planning.intentions``: its style shows within a few steps, its
turn hardly before it takes it); ``workers=N`` plays its futures in N processes
(``FuturePool``), to the same decisions. Its defaults (``IMAGINED``) were chosen on the
tuning seeds:

    imagined:futures=6,horizon=6,frequency=5,accept=1
"""

from __future__ import annotations

import functools
import time
from typing import Any, Callable

import numpy as np

from mtd_ros.core.tasks import SLOW_DOWN, SPEED_UP
from mtd_ros.planning.imagine import (
    UNSEEN_DENSITY,
    draw_turn,
    empty_template,
    imagine,
    reseed,
)
from mtd_ros.planning.intentions import Intentions
from mtd_ros.planning.memory import MOTIONS, Memory
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.policies.rule import MapRulePolicy
from mtd_ros.wire.messages import Observation

TEACHER: dict[str, float] = {"merge_pet": 1.0, "lead_angle": 60.0, "waiting_gap": 25.0}
"""the rule the planner checks: the shipped GPT's teacher"""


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


def observed_cars(vehicles: list[Any], matrix: np.ndarray, tolerance: float = 1e-3) -> list[Any]:
    """The cars among ``vehicles`` that ``matrix`` (an observation: rows of presence, x, y, ...) holds, matched by
    position. Not the road's nearest cars now: highway-env observes before it removes the cars leaving and spawns
    new ones, and a car spawned far out on a crossing arm can be nearer along the ego's lane than one observed."""
    rows = matrix[1:][matrix[1:, 0] > 0.5, 1:3]
    if not len(rows):
        return []
    return [v for v in vehicles if np.abs(rows - v.position).max(axis=1).min() < tolerance]


def observed_branch(sim: Any, matrix: np.ndarray, also: Any = ()) -> Any:
    """A copy of ``sim`` (``Simulation.branch``) holding only the ego and the cars the observation ``matrix`` holds,
    everything else as it is: the real scene without what a tracker would have to add. ``also``: the ``id`` of
    more cars to keep (those observed earlier: what a perfect tracker would add)."""
    branch = sim.branch()
    env = sim.env.unwrapped
    seen = {id(v) for v in observed_cars(env.road.vehicles, matrix)} | set(also)
    branch.env.unwrapped.road.vehicles = [c for v, c in zip(env.road.vehicles, branch.env.unwrapped.road.vehicles)
                                          if v is env.vehicle or id(v) in seen]
    return branch


class FuturesCheck:
    """A proposal checked on sampled futures (the module docstring): ``check(obs, proposal) -> action``.

    ``make_future`` builds one future of the step, a ``Simulation``, from the observation and a seed: a redrawn
    copy of the live simulator (``sampled``) or the scene rebuilt from the observation (``imagined``); ``on_exit``
    says whether the ego is on its exit lane already. After the first action the rule drives every future on.
    """

    def __init__(self, make_future: Callable[[Observation, list[int]], Any], on_exit: Callable[[Observation], bool],
                 futures: int = 3, horizon: int = 6, frequency: int = 15, draw: int = 0, accept: int = 0,
                 stall: bool = False, patience: float = 0.0, wait: bool | str = False, rush: bool = False,
                 margin: int = 0,
                 scenario: Any = None, name: str = "sampled", memory: Any = None, pool: Any = None,
                 intentions: Any = None) -> None:
        if int(futures) < 1 or int(horizon) < 0 or int(frequency) < 1:
            raise PolicyError(f"{name}: futures >= 1, horizon >= 0 and frequency >= 1, got {futures}, {horizon}, "
                              f"{frequency}")
        if float(patience) < 0:
            raise PolicyError(f"{name}: patience is the episode time [s] from which accept applies and waiting is "
                              f"no longer weighed, >= 0, got {patience}")
        if not 0 <= int(margin) < int(futures):
            raise PolicyError(f"{name}: margin: another action replaces a failed proposal if it crashes in more "
                              f"than margin fewer of the {futures} futures: 0..{int(futures) - 1}, got {margin}")
        if not 0 <= int(accept) < int(futures):
            raise PolicyError(f"{name}: accept is how many of the {futures} futures the proposal may crash in and "
                              f"still be taken: 0..{int(futures) - 1}, got {accept}")
        per_decision = getattr(scenario, "policy_frequency", 1)
        if int(frequency) % per_decision:
            raise PolicyError(f"{name}: frequency must be a multiple of the scenario's policy_frequency "
                              f"({per_decision}), got {frequency}")
        self.make_future, self.on_exit, self.memory, self.pool = make_future, on_exit, memory, pool
        self.intentions = intentions
        self.beliefs: np.ndarray | None = None
        """the latest step's beliefs over the observed cars' styles and turns (``mtd_ros.planning.intentions``), where the
        check has ``intentions``"""
        self.futures, self.horizon, self.frequency = int(futures), int(horizon), int(frequency)
        self.draw, self.accept, self.stall, self.patience = int(draw), int(accept), bool(stall), float(patience)
        if wait not in (True, False, "junction"):
            raise PolicyError(f"{name}: wait is true (waiting throughout weighed beside each action), junction (the "
                              f"same, once the ego is past its line) or false, got {wait!r}")
        self.wait, self.rush, self.margin = wait, bool(rush), int(margin)
        self.rule = MapRulePolicy(**TEACHER, scenario=scenario)
        self.seed = 0
        self.checked = self.overruled = 0
        self.late = False
        """set by a realtime decision node while the answer is late already: then the proposal goes unchecked"""
        self.deadline: float | None = None
        """set by a realtime decision node: when the answer is due (``time.time()``). A failed proposal's
        alternatives are played only while what the proposal's count took still fits before it; if none was,
        the answer is slow down, the simulator's own fallback"""
        self.cut = 0
        """checks whose alternatives the deadline cut short, over the check's life (a node logs it)"""
        self.scene: Observation | None = None
        """the latest step's scene: the observation, with the memory's cars where it has one"""

    def reset(self, task: str, seed: int) -> None:
        self.rule.reset(task, seed)
        if self.memory is not None:
            self.memory.reset()
        if self.intentions is not None:
            self.intentions.reset()
        if self.pool is not None and self.pool.pool is None:
            self.pool.start(task)
        self.seed = int(seed)
        self.checked = self.overruled = 0

    def __call__(self, obs: Observation, proposal: int) -> int:
        scene = self.scene = obs if self.memory is None else self.memory(obs)  # every step: it tracks the cars
        if self.intentions is not None:
            self.beliefs = self.intentions(obs)
        if self.late or not self._matters(obs, proposal):
            return proposal
        self.checked += 1
        seeds = self.seeds(obs)
        futures = self.build(scene, seeds) if self.pool is None else []

        def count(action: int, stop_at: int | None = None, hold: bool = False) -> int:
            if self.pool is not None:
                return self.pool.crashes(scene, seeds, action, stop_at, hold, self.beliefs)
            return self._crashes(futures, action, stop_at, hold)

        started = time.time()
        crashes = count(proposal)
        holding_out = obs.stamp < self.patience
        if crashes <= (0 if holding_out else self.accept):
            return proposal
        spent = time.time() - started
        best = (crashes - self.margin, 0, -proposal)  # another action beats it by crashing in fewer than that
        plans = [(action, False) for action in sorted({0, 1, 2} - {proposal}, reverse=True)]
        past_line = self.wait == "junction" and bool(self.rule.stands_in_junction(obs.matrix, obs.task, speed=np.inf))
        waits = (self.wait is True or past_line) and (holding_out or not self.patience)
        plans += [(SLOW_DOWN, True)] * waits + [(SPEED_UP, True)] * self.rush
        for action, hold in plans:
            if self.deadline is not None and time.time() + spent > self.deadline:
                self.cut += 1
                if best[2] == -proposal:  # nothing better found in time
                    best = (best[0], 0, -SLOW_DOWN)
                break
            best = min(best, (count(action, stop_at=best[0], hold=hold), 1, -action))  # fewer crashes beat it
        action = -best[2]
        self.overruled += action != proposal
        return action

    def seeds(self, obs: Observation) -> list[list[int]]:
        """The seed of each of the step's futures: from the episode's seed and the step, so a rerun decides the
        same (``draw`` 0: the futures its recorded drives used)."""
        extra = [self.draw] if self.draw else []
        return [[self.seed, obs.step, m, *extra] for m in range(self.futures)]

    def counts(self, obs: Observation, scene: Observation | None = None, hold: bool = False) -> list[int]:
        """In how many of the step's futures each action (slow down, cruise, speed up) crashes, the rule driving on
        (``hold``: the action held throughout): what the check weighs at ``obs``, on ``scene`` (default: ``obs``;
        a memory's scene holds its kept cars). For tools that show a decision; the check itself stops counting
        where a count no longer matters."""
        futures = self.build(obs if scene is None else scene, self.seeds(obs))
        return [self._crashes(futures, action, hold=hold) for action in (0, 1, 2)]

    def build(self, scene: Observation, seeds: list[list[int]]) -> list[Any]:
        """The futures of ``scene``, one per seed, simulated at the check's frequency."""
        futures = [self.make_future(scene, seed) for seed in seeds]
        for future in futures:
            future.env.unwrapped.config["simulation_frequency"] = self.frequency
        return futures

    def _matters(self, obs: Observation, proposal: int) -> bool:
        """Where the proposal commits the ego or it is committed: after the proposal it could no longer stop
        before its line (the rule keeps it able to stop until it accepts a gap), and it is not yet on its exit."""
        if self.on_exit(obs):
            return False
        return not self.rule.stays_able_to_stop(obs.matrix, obs.task, proposal)

    def _crashes(self, futures: list[Any], action: int, stop_at: int | None = None, hold: bool = False) -> int:
        """In how many of ``futures`` the ego crashes after ``action``, the rule driving on for ``horizon``
        (``hold``: ``action`` held throughout instead; counted up to ``stop_at``, where the count stops
        mattering)."""
        crashes = 0
        for future in futures:
            if stop_at is not None and crashes >= stop_at:
                break
            branch = future.branch()
            obs = branch.step(action)
            for _ in range(self.horizon):
                if obs.done:
                    break
                obs = branch.step(action if hold else int(self.rule.act(obs)))
            crashes += obs.outcome == "crashed" or (self.stall and not obs.done
                                                     and self.rule.stands_in_junction(obs.matrix, obs.task))
        return crashes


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


REDRAWS: dict[Any, dict[str, bool]] = {True: {}, "turns": {"styles": False}, "styles": {"turns": False}, False: {}}
"""``sampled``'s ``redraw``: what its futures draw again (``redraw_hidden``'s switches); False: nothing"""


@register("sampled", needs_simulator=True, takes_scenario=True)
class SampledFuturesPolicy(CheckedRule):
    """The rule, checked on redrawn copies of the simulator; see the module docstring."""

    name = "sampled"

    def __init__(self, simulator: Any, futures: int = 3, horizon: int = 6, frequency: int = 15, draw: int = 0,
                 accept: int = 0, observed: bool = False, remembered: bool = False, redraw: bool | str = True,
                 scenario: Any = None) -> None:
        if remembered and not observed:
            raise PolicyError("sampled: remembered=true keeps, beside the observed cars, those observed earlier in "
                              "the episode; it needs observed=true (without it every car is kept)")
        self.simulator, self.observed, self.remembered = simulator, bool(observed), bool(remembered)
        if redraw not in REDRAWS:
            raise PolicyError(f"sampled: redraw is what the futures draw again: true (the turns and styles), turns, "
                              f"styles or false (nothing: the real future), got {redraw!r}")
        self.redraw = redraw if isinstance(redraw, str) else bool(redraw)
        self.sighted: dict[int, Any] = {}
        """the cars observed so far this episode, by ``id`` (held, so that no new car takes an old one's id)"""
        self.check = FuturesCheck(self._future, self._on_exit, futures=futures, horizon=horizon, frequency=frequency,
                                  draw=draw, accept=accept, scenario=scenario, name=self.name)

    def reset(self, task: str, seed: int) -> None:
        super().reset(task, seed)
        self.sighted = {}

    def act(self, obs: Observation) -> int:
        if self.remembered:
            self.sighted.update((id(v), v) for v in observed_cars(self.simulator.env.unwrapped.road.vehicles,
                                                                   obs.matrix))
        return super().act(obs)

    def _future(self, obs: Observation, seed: list[int]) -> Any:
        """A redrawn copy of the simulator; ``observed``: holding only the cars the ego observes (what a perfect
        tracker would not add), to measure what the unseen cars are worth against the rest of the real state;
        ``remembered``: and those it observed earlier in the episode, where they are now (a perfect tracker);
        ``redraw=false``: nothing drawn again, every future the real one (the check's rule against the truth)."""
        branch = observed_branch(self.simulator, obs.matrix, also=self.sighted) if self.observed else \
            self.simulator.branch()
        return redraw_hidden(branch, seed, **REDRAWS[self.redraw]) if self.redraw is not False else branch

    def _on_exit(self, obs: Observation) -> bool:
        return self.simulator.env.unwrapped.vehicle.lane_index[0].startswith("il")


IMAGINED: dict[str, Any] = {"futures": 6, "horizon": 6, "frequency": 5, "accept": 1, "patience": 0, "wait": False,
                              "rush": False, "margin": 0, "styles": False, "memory": 0, "motion": "constant",
                              "unseen": 0.0, "stratify": False, "intentions": False, "workers": 1}
"""``imagined``'s defaults, chosen on the tuning seeds 500-549 (docs/scenario.md)"""


@register("imagined", takes_scenario=True)
class ImaginedFuturesPolicy(CheckedRule):
    """The rule, checked on futures rebuilt from the observation (``mtd_ros.planning.imagine``): ``sampled`` that a
    decision node can run."""

    name = "imagined"

    def __init__(self, futures: int = IMAGINED["futures"], horizon: int = IMAGINED["horizon"],
                 frequency: int = IMAGINED["frequency"], draw: int = 0, accept: int = IMAGINED["accept"],
                 stall: bool = False, patience: float = IMAGINED["patience"], wait: bool | str = IMAGINED["wait"],
                 rush: bool = bool(IMAGINED["rush"]),
                 margin: int = IMAGINED["margin"], styles: bool = bool(IMAGINED["styles"]),
                 memory: float = IMAGINED["memory"], motion: str = IMAGINED["motion"],
                 unseen: float = IMAGINED["unseen"],
                 stratify: bool = bool(IMAGINED["stratify"]), intentions: bool = bool(IMAGINED["intentions"]),
                 workers: int = IMAGINED["workers"], scenario: Any = None) -> None:
        self.check = imagined_check(scenario, self.name, futures=futures, horizon=horizon, frequency=frequency,
                                    draw=draw, accept=accept, stall=stall, patience=patience, wait=wait, rush=rush,
                                    margin=margin, styles=styles, memory=memory, motion=motion, unseen=unseen,
                                    stratify=stratify, intentions=intentions, workers=workers)


def imagined_check(scenario: Any = None, name: str = "imagined", **settings: Any) -> FuturesCheck:
    """A ``FuturesCheck`` on scenes rebuilt from the observation alone (what ``imagined`` and ``gpt:check=imagined``
    run); ``settings`` as ``FuturesCheck`` takes them (futures, horizon, frequency, draw, accept, stall,
    patience), ``memory``: for how many seconds a car that left the observation is kept in the scenes (0: none;
    ``mtd_ros.planning.memory``), ``unseen``: the density [cars/m] of the cars drawn where a full observation cannot vouch
    for the road (0: none; ``mtd_ros.planning.imagine.add_unseen``), ``stratify``: the approaching cars' turns stratified
    over the step's futures (``mtd_ros.planning.imagine.stratified_turns``), ``intentions``: each car's style and turn drawn
    from a belief inferred from how it moved (``mtd_ros.planning.intentions``; instead of ``styles`` and ``stratify``), and
    ``workers``: how many processes play the futures (1: this one)."""
    from mtd_ros.core.scenario import ScenarioConfig

    config = scenario or ScenarioConfig()
    settings = {**IMAGINED, **settings}
    keep, workers, styles = float(settings.pop("memory")), int(settings.pop("workers")), bool(settings.pop("styles"))
    motion = str(settings.pop("motion"))
    unseen, stratify = float(settings.pop("unseen")), bool(settings.pop("stratify"))
    intentions = bool(settings.pop("intentions"))
    if keep < 0:
        raise PolicyError(f"{name}: memory is how many seconds an unseen car is kept, >= 0, got {keep:g}")
    if not 0 <= unseen <= 0.1:
        raise PolicyError(f"{name}: unseen is a density of cars per metre of approach lane, in [0, 0.1] "
                          f"(the scenario's traffic: {UNSEEN_DENSITY}), got {unseen:g}")
    if workers < 1:
        raise PolicyError(f"{name}: workers is how many processes play the futures, >= 1, got {workers}")
    if motion not in MOTIONS:
        raise PolicyError(f"{name}: motion is how the memory moves a car it keeps: one of {', '.join(MOTIONS)}, "
                          f"got {motion!r}")
    memory = tracker(config, keep, motion) if keep else None
    if intentions and (styles or stratify):
        raise PolicyError(f"{name}: intentions draws each car's style and turn from its belief; it replaces styles "
                          f"and stratify, so give one of them")
    pool = FuturePool(workers, config, {**settings, "styles": styles, "unseen": unseen, "stratify": stratify}
                      ) if workers > 1 else None

    def make_future(obs: Observation, seed: list[int]) -> Any:
        stratum = (seed[2], [*seed[:2], *seed[3:]]) if stratify else None  # seed: [episode seed, step, future, ...]
        return imagine(obs, seed, template(obs.task, config), config, styles, unseen, stratum, check.beliefs)

    check = FuturesCheck(make_future,
                         lambda obs: check.rule.on_exit(obs.matrix, obs.task),
                         **settings, scenario=config, name=name, memory=memory, pool=pool,
                         intentions=believer(config) if intentions else None)
    return check


def tracker(config: Any, keep: float, motion: str = "constant") -> Memory:
    """A ``Memory`` on ``config``'s maps that keeps a car for ``keep`` seconds after it leaves the observation, moved
    on by ``motion`` (``mtd_ros.planning.memory.MOTIONS``; ``simulated`` plays the previous scene on, rebuilt by ``imagine``
    from a seed of the episode and step)."""

    def simulate(scene: Observation) -> Any:
        return imagine(scene, [scene.seed, scene.step, 1 << 20], template(scene.task, config), config)

    return Memory(lambda task: template(task, config).road.network, keep=keep, motion=motion, simulate=simulate)


def believer(config: Any, **settings: Any) -> Intentions:
    """An ``Intentions`` on ``config``'s maps: each hypothesis is the previous scene rebuilt by ``imagine`` with
    every car's style and turn set, played on at the scenario's own frequency; ``settings`` as ``Intentions`` takes
    them (``speed_noise``, ``position_noise``, ...)."""

    def simulate(scene: Observation, beliefs: np.ndarray) -> Any:
        return imagine(scene, [scene.seed, scene.step, 1 << 21], template(scene.task, config), config,
                       beliefs=beliefs)

    return Intentions(simulate, style_weights=config.style_weights, **settings)


class FuturePool:
    """Imagined futures played in ``workers`` processes, each rebuilding its scenes from the observation and a
    seed: the counts ``FuturesCheck._crashes`` gives, sooner. The processes start at the first episode's reset
    (or else at the first check)."""

    def __init__(self, workers: int, config: Any, settings: dict[str, Any]) -> None:
        self.workers, self.config, self.settings = int(workers), config, dict(settings)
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
                                            initializer=_start_worker, initargs=(self.config, self.settings))
            weakref.finalize(self, self.pool.shutdown, cancel_futures=True)
        self.warming = [self.pool.submit(_warm, task) for _ in range(self.workers)]

    def wait(self) -> None:
        """Until the processes started by ``start`` have built their map (a benchmark times warm processes)."""
        for job in self.warming:
            job.result()

    def crashes(self, scene: Observation, seeds: list[list[int]], action: int, stop_at: int | None = None,
                hold: bool = False, beliefs: np.ndarray | None = None) -> int:
        """In how many futures of ``scene`` (one per seed) the ego crashes after ``action``; counted a batch of
        ``workers`` futures at a time up to ``stop_at``, so a count at or past it may be larger than
        ``_crashes`` gives (it still loses)."""
        if self.pool is None:
            self.start(scene.task)
        crashes = 0
        for first in range(0, len(seeds), self.workers):
            if stop_at is not None and crashes >= stop_at:
                break
            jobs = [(scene, seed, action, hold, beliefs) for seed in seeds[first:first + self.workers]]
            crashes += sum(self.pool.map(_play, jobs))
        return crashes


_WORKER: dict[str, Any] = {}
"""a pool process's check and scenario"""


def _start_worker(config: Any, settings: dict[str, Any]) -> None:
    _WORKER.update(check=imagined_check(config, **settings), config=config)


@functools.lru_cache(maxsize=None)
def template(task: str, config: Any) -> Any:
    """``task``'s empty intersection (``empty_template``), built once per process: ``imagine`` copies it."""
    return empty_template(task, config)


def _warm(task: str) -> None:
    template(task, _WORKER["config"])


def _play(job: tuple[Observation, list[int], int, bool, np.ndarray | None]) -> int:
    scene, seed, action, hold, beliefs = job
    check: FuturesCheck = _WORKER["check"]
    check.beliefs = beliefs
    check.rule.reset(scene.task, scene.seed)
    return check._crashes(check.build(scene, [seed]), action, hold=hold)


__all__ = ["CheckedRule", "FuturePool", "FuturesCheck", "ImaginedFuturesPolicy", "RealtimeHooks", "observed_branch",
           "observed_cars", "tracker",
           "SampledFuturesPolicy", "believer", "imagined_check", "redraw_hidden", "template"]
