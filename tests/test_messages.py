import json

import numpy as np
import pytest

from mtd_ros.sim.simulation import Simulation
from mtd_ros.wire import messages as m


@pytest.fixture(scope="module")
def obs_doc():
    return Simulation().start(0, "left", 0).to_doc()


def good_action():
    return m.action_doc(episode=0, step=0, action=2, policy="rule", latency_ms=0.4)


def good_event():
    return m.episode_event_doc("end", 3, "right", 7, outcome="arrived", length=12, **{"return": 10.5})


def test_observation_round_trip(obs_doc):
    text = m.encode(obs_doc)
    back = m.Observation.from_doc(m.decode(text, m.OBSERVATION))
    assert back.task == "left" and back.step == 0 and back.features == tuple(obs_doc["features"])
    np.testing.assert_array_equal(back.matrix, np.asarray(obs_doc["matrix"]))


@pytest.mark.parametrize("doc", [good_action(), good_event()])
def test_action_and_event_round_trip(doc):
    assert m.decode(m.encode(doc)) == doc


def _mutated(doc, path, value):
    doc = json.loads(json.dumps(doc))
    target = doc
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return doc


@pytest.mark.parametrize(
    "path, value, why",
    [
        (("task",), "u_turn", "task"),
        (("schema",), "mtd_ros/Observation/2", "unknown schema or version"),
        (("schema",), "mtd_ros/Nope/1", "unknown schema"),
        (("step",), -1, "step"),
        (("episode",), "zero", "episode"),
        (("outcome",), "exploded", "outcome"),
        (("matrix", 0), [1.0, 2.0], r"matrix\[0\]: has 2 values but there are 6 features"),
        (("matrix",), [], "matrix"),
        (("features",), [], "features"),
        (("done",), "yes", "done"),
    ],
)
def test_invalid_observations_say_which_field(obs_doc, path, value, why):
    with pytest.raises(m.MessageError, match=why):
        m.decode(json.dumps(_mutated(obs_doc, path, value)))


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_numbers_are_invalid(obs_doc, literal):
    text = json.dumps(obs_doc).replace('"reward": 0.0', f'"reward": {literal}')
    assert literal in text
    with pytest.raises(m.MessageError, match="non-finite"):
        m.decode(text)


def test_non_finite_numbers_cannot_be_encoded(obs_doc):
    doc = _mutated(obs_doc, ("matrix", 1, 2), float("nan"))
    with pytest.raises(m.MessageError, match=r"matrix\[1\]\[2\].*non-finite"):
        m.encode(doc)


@pytest.mark.parametrize(
    "path, value, why",
    [(("action",), 3, "action"), (("action_name",), "reverse", "action_name"), (("latency_ms",), -1, "latency_ms"),
     (("extra",), 1, "Additional properties")],
)
def test_invalid_actions(path, value, why):
    with pytest.raises(m.MessageError, match=why):
        m.decode(json.dumps(_mutated(good_action(), path, value)))


def test_end_event_needs_its_outcome():
    doc = good_event()
    del doc["outcome"]
    with pytest.raises(m.MessageError, match="outcome"):
        m.validate(doc)


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", '"text"', b"\xff\xfe"])
def test_garbage_is_rejected_clearly(text):
    with pytest.raises(m.MessageError):
        m.decode(text)


def test_decode_checks_the_expected_schema():
    with pytest.raises(m.MessageError, match="expected"):
        m.decode(m.encode(good_action()), expected=m.OBSERVATION)


def _too_deep_by_regex(text: str, limit: int) -> bool:
    """The pre-scan as it was written first (regex passes over str): the reference for the byte passes."""
    if text.count("[") + text.count("{") <= limit:
        return False
    brackets = m._NOT_BRACKET.sub("", m._STRING.sub("", text))
    for _ in range(limit):
        shorter = brackets.replace("[]", "").replace("{}", "")
        if len(shorter) == len(brackets):
            return False
        brackets = shorter
    return "[]" in brackets or "{}" in brackets


def test_the_depth_pre_scan_agrees_with_the_regex_reference():
    import random

    rng = random.Random(0)
    alphabet = '[]{}"\\ab:,\n\u00e9'

    def value(depth: int):
        r = rng.random()
        if depth > 5 or r < 0.3:
            return "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 8)))
        if r < 0.6:
            return [value(depth + 1) for _ in range(rng.randint(0, 3))]
        return {"".join(rng.choice(alphabet) for _ in range(rng.randint(0, 4))): value(depth + 1)
                for _ in range(rng.randint(0, 3))}

    for _ in range(3000):
        text = json.dumps(value(0), ensure_ascii=rng.random() < 0.5)
        for limit in (1, 2, 3, 4, 5):
            expected = _too_deep_by_regex(text, limit)
            assert m._too_deep(text, limit) == expected, (text, limit)
            assert m._too_deep(text.encode(), limit) == expected, (text, limit)
