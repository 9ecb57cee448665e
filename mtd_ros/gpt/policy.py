"""The ``gpt`` policy: one MTD-GPT drives all three tasks from a rolling context of its last K steps.

Per episode the policy keeps, for the last K steps, the state, the previous executed
action, the return-to-go and the timestep. The return-to-go starts at the target
return of the episode's task and drops by each step's reward (``obs.reward`` is the
reward of the step that led to the observation). The previous action is what the
policy answered, unless the host says otherwise through ``observe_executed``
(a realtime fallback). ``reset`` or a new episode id starts a new context.

    gpt                                   the shipped checkpoint (mtd_ros/gpt/shipped/gpt.json)
    gpt:checkpoint=runs/gpt/gpt.json      any checkpoint (a run folder works too)
    gpt:target=12.5 / gpt:target=max      one target return (or a statistic of the data's arrived episodes)
    gpt:target_left=11,target_right=10.5  per task
    gpt:context=20                        a shorter context than trained
    gpt:fast=false                        recompute the whole window every step (the reference)
    gpt:decode=policy                     a model with an outcome head: follow its action head only
    gpt:decode=value,margin=0.05          ... follow the action head unless another action's predicted chance
                                          of arriving is higher by more than ``margin`` (the checkpoint's
                                          default, where it has an outcome head)
    gpt:decode=product                    ... the action of most p(action) x p(arrive | action): the data's
                                          policy kept only where it arrived (success-filtered cloning)
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from mtd_ros.messages import Observation
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.tasks import ACTIONS, TASKS

DECODES = ("policy", "value", "product")
SHIPPED = Path(__file__).resolve().parent / "shipped"
SHIPPED_CHECKPOINT = SHIPPED / "gpt.json"


@register("gpt")
class GPTPolicy:
    name = "gpt"

    def __init__(self, checkpoint: str | None = None, target: float | str | None = None,
                 target_left: float | str | None = None, target_straight: float | str | None = None,
                 target_right: float | str | None = None, context: int | None = None, device: str = "cpu",
                 threads: int | None = None, vehicles_count: int | None = None, fast: bool = True,
                 decode: str | None = None, margin: float | None = None) -> None:
        import torch

        from mtd_ros.gpt.checkpoint import CheckpointError, load
        from mtd_ros.gpt.inference import FastDecoder

        if checkpoint is None:
            if not SHIPPED_CHECKPOINT.exists():
                raise PolicyError(
                    "gpt: no checkpoint given and none is shipped in mtd_ros/gpt/shipped/; train one with "
                    "`mtd train-gpt --data DATASET -o runs/gpt` and run `gpt:checkpoint=runs/gpt/gpt.json` "
                    "(or ship it: `python -m mtd_ros.gpt.ship --source runs/gpt`)")
            checkpoint = str(SHIPPED_CHECKPOINT)
        if threads is not None:
            torch.set_num_threads(int(threads))
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        try:
            self.checkpoint = load(checkpoint, vehicles_count=None if vehicles_count is None else int(vehicles_count),
                                   device=device)
        except CheckpointError as exc:
            raise PolicyError(f"gpt: {exc}") from None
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
        self.decode, self.margin = self._decoding(decode, margin)
        self.device = device
        self._torch = torch
        self._decoder = FastDecoder(self.model)
        self._prepare_embedding()
        self._episode: int | None = None
        self.reset(TASKS[0], 0)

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

    def _decoding(self, decode: str | None, margin: float | None) -> tuple[str, float]:
        default = self.checkpoint.meta.get("decode") or {}
        decode = decode or default.get("rule") or ("value" if self.config.value_head else "policy")
        if decode not in DECODES:
            raise PolicyError(f"gpt: decode must be one of {', '.join(DECODES)}, got {decode!r}")
        if decode != "policy" and not self.config.value_head:
            raise PolicyError(f"gpt: decode={decode} needs a model with an outcome head (mtd train-gpt --value-head); "
                              "this checkpoint has none")
        margin = float(default.get("margin", 0.0) if margin is None else margin)
        if not 0.0 <= margin <= 1.0:
            raise PolicyError(f"gpt: margin is a difference of probabilities, 0..1, got {margin}")
        return decode, margin

    def _prepare_embedding(self) -> None:
        """Per-token embedding weights as plain tensors, so one step costs a handful of ops."""
        m, c, torch = self.model, self.config, self._torch
        with torch.inference_mode():
            self._time = m.wte_time.weight.detach().clone()
            if c.layout == "step":
                self._w_step = m.embed_step.weight.detach().clone()
                self._b_step = m.embed_step.bias.detach().clone()
                self._step_in = np.zeros(m.embed_step.in_features, np.float32)
            else:
                task = m.embed_task.weight.detach().clone() if c.task_input else torch.zeros(len(TASKS), c.n_embd)
                self._task_vec = task.to(self._time.device)
                self._w_state, self._b_state = m.embed_state.weight.detach().clone(), m.embed_state.bias.detach().clone()
                self._w_rtg, self._b_rtg = m.embed_rtg.weight[:, 0].detach().clone(), m.embed_rtg.bias.detach().clone()
                self._action = m.embed_action.weight.detach().clone()

    # ---- the Policy protocol ------------------------------------------------

    def reset(self, task: str, seed: int) -> None:
        if task not in TASKS:
            raise PolicyError(f"gpt: unknown task {task!r}; known: {', '.join(TASKS)}")
        self.task = task
        self.rtg = self.targets[task]
        self.prev_action: int | None = None
        self.steps = 0
        self.window: deque[tuple[np.ndarray, float, int, int]] = deque(maxlen=self.context)
        self._tokens: deque[Any] = deque(maxlen=self.context)
        self._slid = False
        self._decoder.reset()

    def observe_executed(self, action: int) -> None:
        """The action the car executed on the last step, where it differs from what ``act`` answered."""
        self.prev_action = int(action)

    def act(self, obs: Observation) -> int:
        from mtd_ros.features import normalise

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
        state = normalise(obs.matrix).reshape(-1)
        prev = len(ACTIONS) if self.prev_action is None or not self.config.action_input else self.prev_action
        timestep = min(int(obs.step), self.config.max_timestep - 1)
        self.window.append((state, self.rtg, prev, timestep))
        with self._torch.inference_mode():
            logits = self._fast_logits() if self.fast else self.full_logits()
        self.steps += 1
        self.last_logits = logits
        self.prev_action = self._choose(logits)
        return self.prev_action

    def _choose(self, logits) -> int:
        action = int(logits[:len(ACTIONS)].argmax())
        if self.decode == "product":
            policy = self._torch.softmax(logits[:len(ACTIONS)], 0)
            return int((policy * self._torch.sigmoid(logits[len(ACTIONS):])).argmax())
        if self.decode == "value":
            arrive = self._torch.sigmoid(logits[len(ACTIONS):])
            best = int(arrive.argmax())
            if float(arrive[best] - arrive[action]) > self.margin:
                action = best
        return action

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

    def _fast_logits(self):
        torch = self._torch
        state, rtg, prev, timestep = self.window[-1]
        c, task = self.config, TASKS.index(self.task)
        if c.layout == "step":
            x = self._step_in
            n = c.state_dim
            x[:n] = state
            x[n] = rtg / c.rtg_scale if c.rtg_input else 0.0
            x[n + 1:] = 0.0
            x[n + 1 + prev] = 1.0
            if c.task_input:
                x[n + 2 + len(ACTIONS) + task] = 1.0
            new = (torch.addmv(self._b_step, self._w_step, torch.from_numpy(x).to(self.device))
                   + self._time[timestep])[None]
            group = new
        else:
            base = self._time[timestep] + self._task_vec[task]
            g = self._b_rtg + self._w_rtg * (rtg / c.rtg_scale if c.rtg_input else 0.0) + base
            s = torch.addmv(self._b_state, self._w_state, torch.from_numpy(state).to(self.device)) + base
            group = torch.stack([g, s])
            new = group
            if self._tokens:
                last_t = self.window[-2][3] if len(self.window) > 1 else timestep - 1
                a = self._action[prev] + self._time[last_t] + self._task_vec[task]
                self._tokens[-1] = torch.cat([self._tokens[-1], a[None]])
                new = torch.cat([a[None], group])
        if len(self._tokens) == self.context:
            self._slid = True
        self._tokens.append(group)
        if self._slid:
            return self._decoder.recompute(torch.cat(list(self._tokens)))
        return self._decoder.extend(new)
