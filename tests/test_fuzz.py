"""The fuzzer's cases against the decoder: every invalid one is refused with a reason, quickly."""

from __future__ import annotations

import time
from collections import Counter

import pytest

from mtd_ros.wire.fuzz import Fuzzer, template
from mtd_ros.wire.messages import (
    ACTION,
    EPISODE_EVENT,
    OBSERVATION,
    MessageError,
    decode,
)


@pytest.mark.parametrize("schema", [OBSERVATION, ACTION, EPISODE_EVENT])
def test_every_invalid_case_is_refused_and_every_well_formed_one_decodes(schema):
    fuzzer = Fuzzer(seed=7)
    kinds: Counter = Counter()
    refusals: Counter = Counter()
    slowest = 0.0
    for _ in range(600):
        case = fuzzer.case(schema, (3, 5))
        kinds[case.kind] += 1
        start = time.perf_counter()
        if case.well_formed:
            doc = decode(case.text, schema)
            if schema != EPISODE_EVENT:
                assert (doc["episode"], doc["step"]) != (3, 5)
        else:
            with pytest.raises(MessageError) as err:
                decode(case.text, schema)
            assert str(err.value) and len(str(err.value)) < 400, case.kind
            refusals[err.value.kind] += 1
        slowest = max(slowest, time.perf_counter() - start)
    assert len(kinds) >= 18, kinds
    assert {"size", "depth", "json", "non_finite", "schema"} <= set(refusals), refusals
    assert slowest < 0.5, f"one case took {slowest:.3f} s to refuse"


def test_the_fuzzer_is_seeded():
    a, b = Fuzzer(seed=3), Fuzzer(seed=3)
    assert [a.case(ACTION).text for _ in range(50)] == [b.case(ACTION).text for _ in range(50)]


def test_templates_are_valid():
    for schema in (OBSERVATION, ACTION, EPISODE_EVENT):
        decode(Fuzzer()._text(template(schema)), schema)
