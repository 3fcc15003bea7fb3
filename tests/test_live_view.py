"""The live view against a real WebSocket client speaking Foxglove's protocol (foxglove.websocket.v1): every
kind of message the graph publishes is advertised with its schema and arrives as sent."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from core.messages import (
    DepthImage, GraspCandidates, JointState, Level, PointCloud, Status, Transform, Transforms,
)
from core.node import RawMessage
from deploy.codec import codec_for
from deploy.live_view import LiveView, LiveViewParams

websockets = pytest.importorskip("websockets.sync.client")


class Reports:
    def __init__(self):
        self.events = []

    def report(self, level, event, message):
        self.events.append((level, event, message))


def samples() -> dict[str, tuple[str, object]]:
    pose = np.eye(4)
    return {
        "/camera/depth": ("DepthImage", DepthImage(1, "camera", np.full((4, 6), 800, np.uint16))),
        "/object/cloud": ("PointCloud", PointCloud(2, "link_base", np.zeros((5, 3), np.float32))),
        "/object/pose": ("Transforms", Transforms(3, (Transform("link_base", "object", pose),))),
        "/grasp/candidates": ("GraspCandidates", GraspCandidates(
            4, "object", "leap", ("0",), ("palm",), np.zeros((1, 1)), pose[None], pose[None, None], np.zeros(1))),
        "/arm/state": ("JointState", JointState(5, "link_base", ("joint1",), np.zeros(1), np.zeros(1), np.zeros(1))),
        "/tf": ("Transforms", Transforms(6, (Transform("link_base", "camera", pose),))),
        "/status": ("Status", Status(7, "motion", Level.INFO, "verdict", "lifted: held 2.0 s")),
    }


def test_a_foxglove_client_receives_every_kind_of_message():
    topics = samples()
    io = Reports()
    view = LiveView(LiveViewParams(topic_types={t: k for t, (k, _) in topics.items()}, port=0), io)
    view.start()
    try:
        assert io.events[-1][1] == "live_view" and "ws://127.0.0.1:" in io.events[-1][2]
        payloads = {t: codec_for(k).encode(m) for t, (k, m) in topics.items()}
        for t, p in payloads.items():  # the first message of a topic opens its channel
            view.on_raw(RawMessage(t, p, 0, 1, 1))
        with websockets.connect(f"ws://127.0.0.1:{view.server.port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as ws:
            channels = {}
            while len(channels) < len(topics):
                message = json.loads(ws.recv(timeout=10))
                if message["op"] == "advertise":
                    channels.update({c["topic"]: c for c in message["channels"]})
            assert channels["/camera/depth"]["schemaName"] == "foxglove.RawImage"
            assert all(c["encoding"] == "protobuf" for c in channels.values())
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": k, "channelId": channels[t]["id"]} for k, t in enumerate(topics)]}))
            received = {}
            for attempt in range(50):
                for t, p in payloads.items():
                    view.on_raw(RawMessage(t, p, 0, 2, 2))
                try:
                    while len(received) < len(topics):
                        frame = ws.recv(timeout=0.5)
                        if isinstance(frame, bytes) and frame[0] == 0x01:  # message data
                            subscription = struct.unpack_from("<I", frame, 1)[0]
                            received[list(topics)[subscription]] = frame[13:]
                except TimeoutError:
                    pass
                if len(received) == len(topics):
                    break
        assert received == payloads
    finally:
        view.close()


def test_the_live_view_serves_loopback_only():
    with pytest.raises(ValueError, match="loopback only"):
        LiveView(LiveViewParams(topic_types={}, host="0.0.0.0", port=0), Reports()).start()
