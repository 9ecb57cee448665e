"""Reading Foxglove's protobuf messages the way a viewer does: from the schema that came with them, with the
``protobuf`` package alone (nothing of this project or of foxglove-sdk decodes them)."""

from __future__ import annotations

from typing import Callable

from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory


def protobuf_decoder(name: str, schema_data: bytes) -> Callable[[bytes], dict]:
    """bytes -> dict (field names as in the .proto, defaults included) for message ``name`` of a FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for proto in files.file:
        pool.Add(proto)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))

    def decode(data: bytes) -> dict:
        return json_format.MessageToDict(cls.FromString(data), preserving_proto_field_name=True,
                                         always_print_fields_with_no_presence=True)

    return decode


def vehicle_entities(update: dict) -> list[dict]:
    """The entities of a decoded SceneUpdate that are vehicles (not the map or the route)."""
    return [e for e in update["entities"] if e["id"] == "ego" or e["id"].startswith("vehicle/")]


SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
"""the Foxglove WebSocket protocol's names: the original, and the one foxglove-sdk's server speaks (0.30 takes only
``foxglove.sdk.v1``: offered ``foxglove.websocket.v1`` alone it answers HTTP 400); the messages are the same"""
MESSAGE_DATA = 0x01
"""binary opcode of a message on a subscribed channel: opcode, subscription id (u32), log time (u64), payload"""


class FoxgloveClient:
    """A Foxglove WebSocket protocol client over a plain ``websockets`` connection.

    It collects the channel advertisements, subscribes by topic and yields (topic, log time, payload) of the
    messages on the subscribed channels; the protocol is Foxglove's published ws-protocol spec.
    """

    def __init__(self, url: str, open_timeout: float = 60.0) -> None:
        from websockets.sync.client import connect

        self.ws = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=open_timeout, max_size=None).__enter__()
        assert self.ws.subprotocol in SUBPROTOCOLS
        self.channels: dict[str, dict] = {}
        self.subscribed: dict[int, str] = {}
        self.server_info: dict | None = None
        self.closed = False

    def _control(self, text: str) -> None:
        import json

        doc = json.loads(text)
        if doc["op"] == "serverInfo":
            self.server_info = doc
        elif doc["op"] == "advertise":
            for channel in doc["channels"]:
                self.channels[channel["topic"]] = channel

    def receive(self, timeout: float) -> tuple[str, int, bytes] | None:
        """The next message on a subscribed channel (control messages are taken on the way); None at timeout or
        once the server has gone (``closed``)."""
        import struct
        import time

        from websockets.exceptions import ConnectionClosed

        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return None
            except ConnectionClosed:
                self.closed = True
                return None
            if isinstance(frame, str):
                self._control(frame)
            elif frame[0] == MESSAGE_DATA:
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                return self.subscribed[sub], log_time, bytes(frame[13:])
        return None

    def wait_for_channels(self, topics: list[str], timeout: float) -> None:
        """Take control messages until every topic of ``topics`` is advertised."""
        import time

        deadline = time.monotonic() + timeout
        while not all(t in self.channels for t in topics):
            assert time.monotonic() < deadline, f"not advertised in {timeout} s: {set(topics) - set(self.channels)}"
            try:
                frame = self.ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            except TimeoutError:
                continue
            if isinstance(frame, str):
                self._control(frame)

    def subscribe(self, *topics: str) -> None:
        import json

        subs = []
        for topic in topics:
            sub = len(self.subscribed) + 1
            self.subscribed[sub] = topic
            subs.append({"id": sub, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def close(self) -> None:
        self.ws.close()
