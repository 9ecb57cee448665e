"""The ``gpt`` policy: one MTD-GPT drives all three tasks from a rolling context of its last K steps.

Per episode the policy keeps, for the last K steps, the state, the previous executed
action, the return-to-go and the timestep. The return-to-go starts at the target
return of the episode's task and drops by each step's reward (``obs.reward`` is the
reward of the step that led to the observation). The previous action is what the
policy answered, unless the host says otherwise through ``observe_executed``
(a realtime fallback). ``reset`` or a new episode id starts a new context.

    gpt                                   the shipped checkpoint (mtd_ros/gpt/shipped/gpt.json)
    gpt:checkpoint=runs/gpt/gpt.json      any checkpoint (a run folder works too)
    gpt:checkpoint=paper                  a checkpoint shipped beside the default (mtd_ros/gpt/shipped/paper/)
    gpt:target=12.5 / gpt:target=max      one target return (or a statistic of the data's arrived episodes)
    gpt:target_left=11,target_right=10.5  per task
    gpt:context=20                        a shorter context than trained
    gpt:fast=false                        recompute the whole window every step (the reference)
    gpt:check=imagined                    the model's action, checked where it commits the ego on futures rebuilt
                                          from the observation (``imagined``'s check with its defaults,
                                          mtd_ros.planning.sampled): where the action crashes in more than one of
                                          the 6, the action that crashes in the fewest; ~0.5 s per checked step
    gpt:check=imagined,check_workers=2    ... its futures played in 2 processes (for realtime: about half the
                                          latency on an idle 2-core machine; in lockstep runs of several
                                          episodes at once, 1)
    gpt:check=imagined,check_futures=12,check_accept=2
                                          ... any of ``imagined``'s settings as ``check_<name>``
                                          (``IMAGINED_SETTINGS`` in mtd_ros.planning.sampled: futures, horizon,
                                          frequency, accept, workers, backend); unset, ``imagined``'s default
    gpt:check=imagined,check_backend=twin,check_futures=64
                                          ... its futures played on the twin (mtd_ros.planning.imagine_twin:
                                          every plan on every future as rows of one TwinBatch)

``check`` names a registered policy with a check (``SETTINGS`` and ``make_check``, as ``imagined`` has): the
variants of the check tried and not shipped are ``check=imagined_variants`` (``mtd_ros.research.imagined_variants``,
its settings as ``check_<name>`` too).

The experiments' models with more heads drive as ``gpt_value`` (an outcome head: ``decode=value|product``,
``margin``) and ``gpt_shield`` (a shield head: ``threshold``, ``take_gaps``), from ``mtd_ros.research``; they
subclass this policy (``_load``, ``_choose``).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from mtd_ros.core.tasks import ACTIONS, TASKS
from mtd_ros.planning.sampled import RealtimeHooks
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.wire.messages import Observation

SHIPPED = Path(__file__).resolve().parent / "shipped"
SHIPPED_CHECKPOINT = SHIPPED / "gpt.json"


@register("gpt", takes_scenario=True)
class GPTPolicy(RealtimeHooks):
    name = "gpt"

    def __init__(self, checkpoint: str | None = None, target: float | str | None = None,
                 target_left: float | str | None = None, target_straight: float | str | None = None,
                 target_right: float | str | None = None, context: int | None = None, device: str = "cpu",
                 threads: int | None = None, vehicles_count: int | None = None, fast: bool = True,
                 check: str = "none", scenario: Any = None, **check_settings: Any) -> None:
        import torch

        from mtd_ros.gpt.checkpoint import CheckpointError
        from mtd_ros.gpt.inference import FastDecoder
        from mtd_ros.gpt.inputs import StateEncoder

        if checkpoint is None:
            if not SHIPPED_CHECKPOINT.exists():
                raise PolicyError(
                    "gpt: no checkpoint given and none is shipped in mtd_ros/gpt/shipped/; train one with "
                    "`mtd train-gpt --data DATASET -o runs/gpt` and run `gpt:checkpoint=runs/gpt/gpt.json` "
                    "(or ship it: `python -m mtd_ros.gpt.ship --source runs/gpt`)")
            checkpoint = str(SHIPPED_CHECKPOINT)
        elif not Path(checkpoint).exists() and (SHIPPED / checkpoint / "gpt.json").is_file():
            checkpoint = str(SHIPPED / checkpoint / "gpt.json")  # a named shipped checkpoint
        if threads is not None:
            torch.set_num_threads(int(threads))
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        try:
            self.checkpoint = self._load(checkpoint, None if vehicles_count is None else int(vehicles_count), device)
        except CheckpointError as exc:
            raise PolicyError(f"{self.name}: {exc}") from None
        self.model = self.checkpoint.model
        path = self.checkpoint.path
        self.checkpoints = [path, path.with_name(self.checkpoint.meta.get("weights", path.stem + ".safetensors"))]
        c = self.config = self.model.config
        self.context = c.context if context is None else int(context)
        if not 1 <= self.context <= c.context:
            raise PolicyError(f"gpt: context must be 1..{c.context} (the trained K), got {context}")
        given = {"left": target_left, "straight": target_straight, "right": target_right}
        self.targets = {t: self._target(t, given[t] if given[t] is not None else target) for t in TASKS}
        self.fast = bool(fast)
        self.check = None
        if check_settings and check == "none":
            raise PolicyError(f"gpt: {', '.join(sorted(check_settings))}: settings of a check; give them with "
                              "check=imagined")
        if check != "none":
            self.check = self._make_check(check, scenario, check_settings)
        self.device = device
        self._torch = torch
        self._decoder = FastDecoder(self.model)
        self._decoder.extend(np.zeros((1, c.n_embd), np.float32))  # loads the compiled step now, not at the first act
        self._encoder = StateEncoder(c.inputs)
        self._prepare_embedding()
        self._episode: int | None = None
        self.trained_tasks = list((self.checkpoint.meta.get("train") or {}).get("tasks") or TASKS)
        self.reset(self.trained_tasks[0], 0)

    def _target(self, task: str, value: float | str | None) -> float:
        if value is None:
            return self.checkpoint.target_returns[task]
        if isinstance(value, (int, float)):
            return float(value)
        stats = (self.checkpoint.meta.get("return_stats") or {}).get(task) or {}
        if value not in stats:
            raise PolicyError(f"gpt: target {value!r} for task {task}: give a number or one of the checkpoint's "
                              f"return statistics {sorted(stats) or '(none recorded)'}")
        return float(stats[value])

    @staticmethod
    def _make_check(check: str, scenario: Any, settings: dict[str, Any]) -> Any:
        """The check of the registered policy ``check`` (one with ``SETTINGS`` and ``make_check``: ``imagined``, or
        one built on it), ``settings`` given as ``check_<name>``."""
        from mtd_ros.policies.base import policy_factory

        try:
            planner = policy_factory(check)
        except PolicyError:
            planner = None
        if not hasattr(planner, "make_check"):
            raise PolicyError(f"gpt: check must be one of none, imagined or another policy with a check "
                              f"(imagined_variants), got {check!r}")
        known = planner.SETTINGS
        wrong = sorted(k for k in settings if not k.startswith("check_") or k[6:] not in known)
        if wrong:
            raise PolicyError(f"gpt: no parameter {', '.join(wrong)}; the check takes "
                              f"{', '.join('check_' + k for k in known)} ({check}'s settings)")
        return planner.make_check(scenario, f"gpt:check={check}", **{k[6:]: v for k, v in settings.items()})

    def _load(self, checkpoint: str, vehicles_count: int | None, device: str) -> Any:
        """The checkpoint (``mtd_ros.gpt.checkpoint.Checkpoint``); a subclass loads its own model class."""
        from mtd_ros.gpt.checkpoint import load

        return load(checkpoint, vehicles_count=vehicles_count, device=device)

    def _prepare_embedding(self) -> None:
        """Per-token embedding weights as NumPy arrays, so one step's embedding costs a handful of operations."""
        m, c = self.model, self.config

        def a(p) -> np.ndarray:
            return np.ascontiguousarray(p.detach().to("cpu", self._torch.float32).numpy())

        self._time = a(m.wte_time.weight) if c.time_input else np.zeros((c.max_timestep, c.n_embd), np.float32)
        if c.layout == "step":
            self._w_step, self._b_step = np.ascontiguousarray(a(m.embed_step.weight).T), a(m.embed_step.bias)
            self._step_in = np.zeros(m.embed_step.in_features, np.float32)
        else:
            self._task_vec = a(m.embed_task.weight) if c.task_input else np.zeros((len(TASKS), c.n_embd), np.float32)
            self._w_state, self._b_state = np.ascontiguousarray(a(m.embed_state.weight).T), a(m.embed_state.bias)
            self._w_rtg, self._b_rtg = a(m.embed_rtg.weight)[:, 0], a(m.embed_rtg.bias)
            self._action = a(m.embed_action.weight)

    # ---- the Policy protocol ------------------------------------------------

    def reset(self, task: str, seed: int) -> None:
        if task not in TASKS:
            raise PolicyError(f"gpt: unknown task {task!r}; known: {', '.join(TASKS)}")
        trained = self.trained_tasks
        if task not in trained:
            raise PolicyError(f"gpt: {self.checkpoint.path} was trained on the {', '.join(trained)} task(s) only, "
                              f"not {task}: run it with --tasks {' '.join(trained)} (or give a multi-task checkpoint)")
        self.task = task
        self.rtg = self.targets[task]
        self.prev_action: int | None = None
        self.steps = 0
        self.window: deque[tuple[np.ndarray, float, int, int]] = deque(maxlen=self.context)
        self._tokens: deque[Any] = deque(maxlen=self.context)
        self._prepared = False
        self._decoder.reset()
        if self.check is not None:
            self.check.reset(task, seed)

    def observe_executed(self, action: int) -> None:
        """The action the car executed on the last step, where it differs from what ``act`` answered."""
        self.prev_action = int(action)

    def prepare(self) -> None:
        """Between decisions: once the window is full, the next step drops its oldest step, and every kept step's
        keys and values change (each lost a predecessor). They do not depend on the next observation, so they are
        recomputed here, after the answer is out, and the next ``act`` costs one cached step. Hosts call this after
        sending the action (``mtd-decide`` does); ``act`` does it itself when they do not: the same numbers."""
        if self.fast and len(self._tokens) == self.context and not self._prepared:
            kept = list(self._tokens)[1:]
            if kept:
                self._decoder.recompute(np.concatenate(kept))
            else:  # a context of one step keeps nothing
                self._decoder.reset()
            self._prepared = True

    def act(self, obs: Observation) -> int:
        if obs.episode != self._episode or (obs.step == 0 and self.steps):
            self._episode = obs.episode
            self.reset(obs.task, obs.seed)
        if obs.task != self.task:
            raise PolicyError(f"gpt: episode {obs.episode} changed task from {self.task} to {obs.task}")
        if self.steps:
            self.rtg -= float(obs.reward)
        expected = self.checkpoint.vehicles_count
        if obs.matrix.shape[0] != expected:
            raise PolicyError(f"gpt: the checkpoint was trained on {expected}-vehicle observations, got "
                              f"{obs.matrix.shape[0]}: run the scenario with vehicles_count={expected}")
        state = self._encoder(obs.matrix, obs.task)
        prev = len(ACTIONS) if self.prev_action is None or not self.config.action_input else self.prev_action
        timestep = min(int(obs.step), self.config.max_timestep - 1)
        self.window.append((state, self.rtg, prev, timestep))
        if self.fast:
            logits = self._fast_logits()
        else:
            with self._torch.inference_mode():
                logits = self.full_logits().cpu().numpy()
        self.steps += 1
        self.last_logits = self._torch.from_numpy(logits)
        self.prev_action = self._choose(logits)
        if self.check is not None:
            self.prev_action = self.check(obs, self.prev_action)
        return self.prev_action

    def _choose(self, logits: np.ndarray) -> int:
        """The action from one step's logits: the action head's argmax (a subclass decodes its other heads)."""
        return int(logits[:len(ACTIONS)].argmax())

    # ---- the two ways to the logits ----------------------------------------

    def full_logits(self):
        """Logits of the last step from ``GPT.forward`` over the whole window (the reference the fast path must equal)."""
        torch = self._torch
        states, rtg, prev, timesteps = zip(*self.window)
        dev = self.device
        logits, _ = self.model(torch.as_tensor(np.stack(states), device=dev)[None],
                               torch.tensor([rtg], dtype=torch.float32, device=dev),
                               torch.tensor([prev], device=dev), torch.tensor([timesteps], device=dev),
                               torch.tensor([TASKS.index(self.task)], device=dev))
        return logits[0, -1]

    def _fast_logits(self) -> np.ndarray:
        self.prepare()  # a no-op unless the window is full and the host did not call it
        state, rtg, prev, timestep = self.window[-1]
        c, task = self.config, TASKS.index(self.task)
        g = rtg / c.rtg_scale if c.rtg_input else 0.0
        if c.layout == "step":
            x = self._step_in
            n = c.state_dim
            x[:n] = state
            x[n] = g
            x[n + 1:] = 0.0
            x[n + 1 + prev] = 1.0
            if c.task_input:
                x[n + 2 + len(ACTIONS) + task] = 1.0
            group = (x @ self._w_step + self._b_step + self._time[timestep])[None]
            new = group
        else:
            base = self._time[timestep] + self._task_vec[task]
            group = np.stack([self._b_rtg + self._w_rtg * np.float32(g) + base,
                              state @ self._w_state + self._b_state + base])
            new = group
            if self._tokens:
                last_t = self.window[-2][3] if len(self.window) > 1 else timestep - 1
                a = self._action[prev] + self._time[last_t] + self._task_vec[task]
                self._tokens[-1] = np.concatenate([self._tokens[-1], a[None]])
                if self.context > 1:  # the previous step stays in the window, and its action token with it
                    new = np.concatenate([a[None], group])
        self._tokens.append(group)
        self._prepared = False
        return self._decoder.extend(new)
