"""The Foxglove scene topic: foxglove-sdk's SceneUpdate (protobuf) in the bag, decoded by the `mcap` reader and the
`protobuf` package from the schema in the file; a bag written before (JSON scene) still opens, renders, converts."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from bag_samples import record
from foxglove_helpers import protobuf_decoder, vehicle_entities
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from mtd_ros import bag
from mtd_ros.cli import main
from mtd_ros.views.foxglove import SCENE_TOPIC, SCHEMA_NAME, add_scene, ego_transform, scene_update
from mtd_ros.views.scene import vehicles

OLD_BAG = Path(__file__).parent / "data" / "json_scene_bag"
"""recorded with `mtd-launch drive --scene` before foxglove-sdk: the scene as JSON with a hand-written schema"""


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    return record(tmp_path_factory.mktemp("fox") / "bag", tasks=("right",), episodes=1, seed=2, scene=True)


def mcap_scenes(folder):
    """(schema, channel, decoded SceneUpdate) of every scene message, read with `mcap` and `protobuf` alone."""
    (file,) = bag.bag_files(folder)
    with open(file, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        out, decoders = [], {}
        for s, c, m in reader.iter_messages(topics=[SCENE_TOPIC]):
            decode = decoders.setdefault(s.id, protobuf_decoder(s.name, s.data))
            out.append((s, c, decode(m.data)))
        return out


def test_every_observation_has_a_scene_update_of_the_sdk_schema(sample):
    observations = [json.loads(m.text()) for m in bag.read_messages(sample, ["/mtd/observation"])]
    scenes = mcap_scenes(sample)
    assert len(scenes) == len(observations) > 5
    for (schema, channel, update), obs in zip(scenes, observations):
        assert (schema.name, schema.encoding, channel.message_encoding) == (SCHEMA_NAME, "protobuf", "protobuf")
        ids = [e["id"] for e in update["entities"]]
        assert ids[:2] == ["map", "route"]
        assert len(vehicle_entities(update)) == len(vehicles(obs))
        assert [d["type"] for d in update["deletions"]] == ["ALL"]  # vehicles that left the scene go
        ego = next(e for e in update["entities"] if e["id"] == "ego")
        assert {kv["key"]: kv["value"] for kv in ego["metadata"]}["step"] == str(obs["step"])


def test_cubes_are_the_observed_vehicles_mirrored_into_a_right_handed_frame(sample):
    observation = json.loads(next(bag.read_messages(sample, ["/mtd/observation"])).text())
    update = scene_update(observation, 123)
    decoded = protobuf_decoder(SCHEMA_NAME, update.get_schema().data)(update.encode())
    present = vehicles(observation)
    cars = vehicle_entities(decoded)
    assert [e["id"] for e in cars] == ["ego", *(f"vehicle/{v.row}" for v in present[1:])]
    assert all(e["frame_id"] == "map" for e in cars)
    ego, cube = present[0], cars[0]["cubes"][0]
    assert cube["pose"]["position"]["x"] == pytest.approx(ego.x, abs=0.01)
    assert cube["pose"]["position"]["y"] == pytest.approx(-ego.y, abs=0.01)
    q = cube["pose"]["orientation"]
    assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(-ego.heading)
    assert cube["size"] == {"x": 5.0, "y": 2.0, "z": 1.5}
    assert "ego | right | step 0" in cars[0]["texts"][0]["text"]
    assert cars[1]["texts"][0]["text"].startswith(f"{present[1].row} | ")
    tf = ego_transform(observation, 123)
    tf = protobuf_decoder("foxglove.FrameTransform", tf.get_schema().data)(tf.encode())
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("map", "ego")
    assert tf["translation"]["y"] == pytest.approx(-ego.y, abs=0.01)


def test_the_bag_stays_a_rosbag2_bag(sample):
    meta = (sample / "metadata.yaml").read_text()
    assert f"name: {SCENE_TOPIC}\n        type: {SCHEMA_NAME}\n        serialization_format: protobuf" in meta
    assert bag.topic_names(sample, encoding="cdr") == ["/mtd/action", "/mtd/episode", "/mtd/observation"]
    (file,) = bag.bag_files(sample)
    with open(file, "rb") as f:  # the ROS topics decode with the ROS 2 decoder as before
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        texts = [m.data for _, _, _, m in reader.iter_decoded_messages(topics=["/mtd/observation"])]
    assert texts and json.loads(texts[0])["schema"] == "mtd_ros/Observation/1"


def test_mtd_bag_scene_adds_the_topic_to_an_existing_bag(sample, tmp_path):
    plain = record(tmp_path / "plain", tasks=("right",), episodes=1, seed=2)
    assert SCENE_TOPIC not in bag.topic_names(plain)
    out = tmp_path / "with_scene"
    assert main(["bag", "scene", str(plain), "-o", str(out)]) == 0
    copied = {t.name: t.count for t in bag.info(out).topics}
    assert copied == {t.name: t.count for t in bag.info(sample).topics}
    assert len(mcap_scenes(out)) == copied[SCENE_TOPIC]
    assert add_scene(out, tmp_path / "again") == copied[SCENE_TOPIC]  # a scene in the source is not copied twice
    assert main(["bag", "scene", str(tmp_path / "nothing"), "-o", str(tmp_path / "x")]) == 2


def test_a_bag_with_the_old_json_scene_still_opens_renders_and_converts(tmp_path, capsys):
    old = tmp_path / "old"
    shutil.copytree(OLD_BAG, old)
    topics = {t.name: t for t in bag.info(old).topics}
    assert (topics[SCENE_TOPIC].type_name, topics[SCENE_TOPIC].serialization) == (SCHEMA_NAME, "json")
    assert main(["bag", "info", str(old)]) == 0
    assert "right       1  (arrived: 1)" in capsys.readouterr().out
    assert main(["render", str(old), "--episode", "0", "-o", str(tmp_path / "old.png"), "--frames", "2"]) == 0
    assert (tmp_path / "old.png").stat().st_size > 1000
    out = tmp_path / "new"
    assert main(["bag", "scene", str(old), "-o", str(out)]) == 0
    scenes = mcap_scenes(out)  # the JSON scene replaced by the SDK's, one per observation
    observations = [json.loads(m.text()) for m in bag.read_messages(old, ["/mtd/observation"])]
    assert len(scenes) == len(observations) == topics[SCENE_TOPIC].count
    assert {s.encoding for s, _, _ in scenes} == {"protobuf"}
    for (_, _, update), obs in zip(scenes, observations):
        assert len(vehicle_entities(update)) == len(vehicles(obs))
