"""Each approaching car's turns spread evenly over a step's futures (tried, not shipped:
``imagined_variants:stratify=true``; docs/research/imagined_variants.md)."""

from __future__ import annotations

from typing import Any, Iterator

import numpy as np


def stratified_turns(index: int, shared: Any) -> Iterator[dict[int, int]]:
    """Each approaching car's turn in future ``index`` of a step whose futures share the seed ``shared``: the
    ``n``-th car of every future gets an order of its three turns drawn from ``shared``, and future ``index`` takes
    the turn at ``index % 3`` of it (a map from the car's origin arm to a destination arm). Over 3 futures each
    car takes each of its turns once, over 6 twice: a proposal that crashes for one turn of one car crashes in
    a third of them, not in a binomial count around it (independent draws: 6 futures hold that turn no more than
    once with chance 0.35)."""
    rng = np.random.default_rng(shared)
    while True:
        order = rng.permutation(3)
        yield {origin: [d for d in range(4) if d != origin][order[index % 3]] for origin in range(4)}
