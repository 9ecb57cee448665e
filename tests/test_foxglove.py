"""The Foxglove scene topic: SceneUpdate documents valid for Foxglove's schema, read back by the `mcap` reader."""

from __future__ import annotations

import json
import math

import jsonschema
import pytest
from bag_samples import record
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from mtd_ros import bag
from mtd_ros.cli import main
from mtd_ros.views.foxglove import SCENE_TOPIC, add_scene, scene_update
from mtd_ros.views.foxglove_schema import SCHEMA_NAME, scene_update_schema
from mtd_ros.views.scene import vehicles


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    return record(tmp_path_factory.mktemp("fox") / "bag", tasks=("right",), episodes=1, seed=2, scene=True)


@pytest.fixture(scope="module")
def validator():
    schema = scene_update_schema()
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
    cls.check_schema(schema)
    return cls(schema)


def mcap_channels(folder):
    """(schema, channel, decoded JSON) of every scene message, read with the `mcap` package alone."""
    (file,) = bag.bag_files(folder)
    with open(file, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        return [(s, c, json.loads(m.data)) for s, c, m in reader.iter_messages(topics=[SCENE_TOPIC])]


def test_every_observation_has_a_valid_scene_update(sample, validator):
    observations = [json.loads(m.text()) for m in bag.read_messages(sample, ["/mtd/observation"])]
    scenes = mcap_channels(sample)
    assert len(scenes) == len(observations) > 5
    for schema, channel, doc in scenes:
        assert (schema.name, schema.encoding, channel.message_encoding) == (SCHEMA_NAME, "jsonschema", "json")
        assert json.loads(schema.data) == scene_update_schema()
        validator.validate(doc)
    assert {e["id"] for e in scenes[0][2]["entities"]} == {"map", "route", "vehicles"}


def test_cubes_are_the_observed_vehicles_mirrored_into_a_right_handed_frame(sample):
    observation = json.loads(next(bag.read_messages(sample, ["/mtd/observation"])).text())
    update = scene_update(observation, 123)
    cars = next(e for e in update["entities"] if e["id"] == "vehicles")
    present = vehicles(observation)
    assert len(cars["cubes"]) == len(present) and cars["frame_id"] == "map"
    ego, cube = present[0], cars["cubes"][0]
    assert cube["pose"]["position"]["x"] == pytest.approx(ego.x, abs=0.01)
    assert cube["pose"]["position"]["y"] == pytest.approx(-ego.y, abs=0.01)
    q = cube["pose"]["orientation"]
    assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(-ego.heading)
    assert cube["size"] == {"x": 5.0, "y": 2.0, "z": 1.5}
    assert "right | step 0" in cars["texts"][0]["text"]


def test_the_bag_stays_a_rosbag2_bag(sample):
    meta = (sample / "metadata.yaml").read_text()
    assert f"name: {SCENE_TOPIC}\n        type: {SCHEMA_NAME}\n        serialization_format: json" in meta
    assert bag.topic_names(sample, encoding="cdr") == ["/mtd/action", "/mtd/episode", "/mtd/observation"]
    (file,) = bag.bag_files(sample)
    with open(file, "rb") as f:  # the ROS topics decode with the ROS 2 decoder as before
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        texts = [m.data for _, _, _, m in reader.iter_decoded_messages(topics=["/mtd/observation"])]
    assert texts and json.loads(texts[0])["schema"] == "mtd_ros/Observation/1"


def test_mtd_bag_scene_adds_the_topic_to_an_existing_bag(sample, tmp_path, validator):
    plain = record(tmp_path / "plain", tasks=("right",), episodes=1, seed=2)
    assert SCENE_TOPIC not in bag.topic_names(plain)
    out = tmp_path / "with_scene"
    assert main(["bag", "scene", str(plain), "-o", str(out)]) == 0
    copied = {t.name: t.count for t in bag.info(out).topics}
    assert copied == {t.name: t.count for t in bag.info(sample).topics}
    for _, _, doc in mcap_channels(out):
        validator.validate(doc)
    assert add_scene(out, tmp_path / "again") == copied[SCENE_TOPIC]  # a scene in the source is not copied twice
    assert main(["bag", "scene", str(tmp_path / "nothing"), "-o", str(tmp_path / "x")]) == 2
