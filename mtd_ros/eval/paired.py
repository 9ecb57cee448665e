"""Two policies on the same episodes: the paired difference of their success rates, and whether it is noise.

Two ``mtd evaluate --json`` runs on the same seeds drive the same traffic, so their
episodes pair up by (task, seed) and the question "is B better than A?" is asked of
the episodes where they differ, not of two independent rates: most seeds are won or
lost by both, and the 95 % intervals of the table's rows overlap far more than the
difference between them is uncertain. Per task:

- the four counts: both arrive, only A, only B, neither;
- B's success minus A's, with the 95 % interval for a difference of paired
  proportions by Newcombe's hybrid score method (Wilson intervals of each rate,
  combined through their correlation: Newcombe, Statistics in Medicine 17, 1998,
  method 10), which stays inside [-1, 1] and behaves at 0 and 100 %, unlike the
  normal approximation;
- McNemar's exact two-sided p-value: the chance, were A and B equally good, of a
  split of the discordant episodes at least this uneven (a binomial test at 1/2).

The runs must share their scenario (``--scenario`` overrides change the traffic);
seeds that only one of them ran are left out, and the count that was paired is shown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from mtd_ros.core.tasks import TASKS
from mtd_ros.eval.evaluation import read_results, wilson_interval


@dataclass(frozen=True)
class PairedTask:
    """One task's paired comparison of policy ``a`` against policy ``b``."""

    task: str
    both: int
    only_a: int
    only_b: int
    neither: int

    @property
    def n(self) -> int:
        return self.both + self.only_a + self.only_b + self.neither

    @property
    def rate_a(self) -> float:
        return (self.both + self.only_a) / self.n

    @property
    def rate_b(self) -> float:
        return (self.both + self.only_b) / self.n

    @property
    def difference(self) -> float:
        """B's success rate minus A's."""
        return self.rate_b - self.rate_a

    def interval(self, z: float = 1.96) -> tuple[float, float]:
        """95 % interval of ``difference`` (Newcombe's method 10)."""
        n, a, b, c, d = self.n, self.both, self.only_a, self.only_b, self.neither
        p1, p2 = self.rate_a, self.rate_b
        l1, u1 = wilson_interval(a + b, n, z)
        l2, u2 = wilson_interval(a + c, n, z)
        denominator = (a + b) * (c + d) * (a + c) * (b + d)
        # the correlation of the two outcomes, its numerator continuity-corrected as in Newcombe's method 10
        cross = a * d - b * c
        cross = cross - n / 2 if cross > n / 2 else min(cross, 0)
        phi = cross / math.sqrt(denominator) if denominator > 0 else 0.0
        delta = math.sqrt(max(0.0, (p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2))
        epsilon = math.sqrt(max(0.0, (u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2))
        theta = p1 - p2  # Newcombe's interval is for A - B; B - A is its mirror
        return (max(-1.0, -(theta + epsilon)), min(1.0, -(theta - delta)))

    def mcnemar_p(self) -> float:
        """McNemar's exact two-sided p-value over the discordant episodes."""
        k, m = min(self.only_a, self.only_b), self.only_a + self.only_b
        if m == 0:
            return 1.0
        tail = sum(math.comb(m, i) for i in range(k + 1)) / 2 ** m
        return min(1.0, 2 * tail)

    def to_dict(self) -> dict[str, Any]:
        low, high = self.interval()
        return {"task": self.task, "n": self.n, "both": self.both, "only_a": self.only_a, "only_b": self.only_b,
                "neither": self.neither, "success_a": self.rate_a, "success_b": self.rate_b,
                "difference": self.difference, "ci95": [low, high], "mcnemar_p": self.mcnemar_p()}


def load_episodes(paths: list[str]) -> dict[str, list[dict[str, Any]]]:
    """Every policy's episodes across ``mtd evaluate --json`` files, which must share their scenario. Raises
    ``ValueError`` for an unreadable file, runs on different scenarios, or a policy in two files."""
    episodes: dict[str, list[dict[str, Any]]] = {}
    scenario: dict[str, Any] | None = None
    for path in paths:
        doc = read_results(path, "episodes_detail")
        if scenario is not None and doc.get("scenario") != scenario:
            raise ValueError(f"{path} ran another scenario than {paths[0]}: their episodes are not the same traffic")
        scenario = doc.get("scenario")
        for label, rows in doc["episodes_detail"].items():
            if label in episodes:
                raise ValueError(f"{path}: policy {label!r} is in another of the files too; pass one of them")
            episodes[label] = rows
    return episodes


def pick_policies(episodes: dict[str, list[dict[str, Any]]], names: list[str] | None) -> tuple[str, str]:
    """The two policies to compare: ``names`` (exact labels), or the only two there are."""
    known = ", ".join(repr(k) for k in episodes)
    if names is None:
        if len(episodes) != 2:
            raise ValueError(f"the files hold {len(episodes)} policies ({known}); name two with --policies A B")
        first, second = episodes
        return first, second
    for name in names:
        if name not in episodes:
            raise ValueError(f"no policy {name!r} in the files; they hold {known}")
    if names[0] == names[1]:
        raise ValueError(f"--policies names {names[0]!r} twice; name two different policies")
    return names[0], names[1]


def compare(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> list[PairedTask]:
    """Per task, the episodes both ran (same task and seed), set side by side. Raises ``ValueError`` where the
    two share no episode, or where one ran an episode twice."""
    def by_seed(rows: list[dict[str, Any]]) -> dict[tuple[str, int], bool]:
        out: dict[tuple[str, int], bool] = {}
        for row in rows:
            key = (row["task"], int(row["seed"]))
            if key in out:
                raise ValueError(f"task {key[0]} seed {key[1]} was run twice by one policy; pair runs one to one")
            out[key] = row["outcome"] == "arrived"
        return out

    arrived_a, arrived_b = by_seed(a), by_seed(b)
    common = arrived_a.keys() & arrived_b.keys()
    if not common:
        raise ValueError("the two policies share no episode (task and seed); run them on the same --seed")
    tasks = []
    for task in [t for t in TASKS if any(k[0] == t for k in common)]:
        pairs = [(arrived_a[k], arrived_b[k]) for k in common if k[0] == task]
        tasks.append(PairedTask(task, sum(x and y for x, y in pairs), sum(x and not y for x, y in pairs),
                                sum(y and not x for x, y in pairs), sum(not x and not y for x, y in pairs)))
    return tasks


def format_paired(label_a: str, label_b: str, rows: list[PairedTask]) -> str:
    lines = [f"A: {label_a}", f"B: {label_b}",
             f"{'task':<9} {'n':>4} {'A %':>6} {'B %':>6} {'B - A [95% CI]':>22} {'both':>5} {'only A':>6} "
             f"{'only B':>6} {'neither':>7} {'McNemar p':>9}"]
    for row in rows:
        low, high = row.interval()
        diff = f"{100 * row.difference:+5.1f} [{100 * low:+5.1f}, {100 * high:+5.1f}]"
        lines.append(f"{row.task:<9} {row.n:>4} {100 * row.rate_a:6.1f} {100 * row.rate_b:6.1f} {diff:>22} "
                     f"{row.both:>5} {row.only_a:>6} {row.only_b:>6} {row.neither:>7} {row.mcnemar_p():9.3f}")
    return "\n".join(lines)
