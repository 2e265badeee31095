"""`flotilla run --sim --foxglove`: a live Foxglove WebSocket server, read with the foxglove-ws protocol.

A `websockets` client speaks the protocol as the Foxglove app does: it takes
the server's serverInfo and channel advertisements (JSON text frames),
subscribes to a channel, and decodes the binary message frames (opcode 1,
uint32 subscription id, uint64 log time in ns, then the message). One pose
message is decoded and checked against the mission (every boat, in the tank
frame, a unit quaternion of yaw only); one counts message too.
"""

import asyncio
import json
import math
import os
import re
import struct
import subprocess
import sys
import threading
from pathlib import Path

import websockets

ROOT = Path(__file__).resolve().parents[1]
TANK = ROOT / "config/missions/tank_experiment.yaml"
PROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 0x01          # server -> client binary opcode


async def first_messages(port, topics, timeout_s=20.0):
    """{topic: (channel advertisement, log time ns, payload bytes)}: the first message of
    each topic that ``topics[topic](payload)`` accepts."""
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=PROTOCOLS) as ws:
        assert ws.subprotocol in PROTOCOLS
        channels, subs, got = {}, {}, {}
        async with asyncio.timeout(timeout_s):
            while len(got) < len(topics):
                frame = await ws.recv()
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "advertise":
                        for ch in msg["channels"]:
                            channels[ch["topic"]] = ch
                            if ch["topic"] in topics and ch["topic"] not in subs.values():
                                sid = len(subs) + 1
                                subs[sid] = ch["topic"]
                                await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                    {"id": sid, "channelId": ch["id"]}]}))
                    continue
                op, sid, log_ns = struct.unpack_from("<BIQ", frame)
                assert op == MESSAGE_DATA
                topic = subs[sid]
                if topic not in got and topics[topic](frame[13:]):
                    got[topic] = (channels[topic], log_ns, frame[13:])
        got["advertised"] = channels
        return got


def test_a_live_sim_run_streams_poses_to_a_foxglove_client(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "ground_station.cli", "run", str(TANK), "--sim",
                             "--foxglove", "--foxglove-port", "0", "--duration", "30", "--quiet",
                             "--log", str(tmp_path / "run.mcap")],
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines, port = [], []
    found = threading.Event()

    def read():
        for line in proc.stderr:
            lines.append(line)
            m = re.search(r"foxglove ws://127\.0\.0\.1:(\d+)", line)
            if m:
                port.append(int(m.group(1)))
                found.set()
        found.set()
    threading.Thread(target=read, daemon=True).start()
    try:
        assert found.wait(60) and port, "".join(lines)
        got = asyncio.run(first_messages(port[0], {
            "/foxglove/poses": lambda data: len(json.loads(data)["poses"]) > 3,   # every body seen
            "/daemon/counts": lambda data: json.loads(data)["team"] == 4}))   # all in the team
    finally:
        proc.terminate()
        proc.wait(30)

    ch, log_ns, data = got["/foxglove/poses"]
    assert (ch["encoding"], ch["schemaName"]) == ("json", "foxglove.PosesInFrame")
    msg = json.loads(data)
    assert msg["frame_id"] == "tank"
    assert msg["timestamp"]["sec"] * 10**9 + msg["timestamp"]["nsec"] == log_ns
    assert len(msg["poses"]) == 4                            # every boat of the mission, no more
    for pose in msg["poses"]:
        p, q = pose["position"], pose["orientation"]
        assert 0 < p["x"] < 4.5 and 0 < p["y"] < 3.0 and p["z"] == 0.0   # in the tank (metres)
        assert q["x"] == q["y"] == 0.0 and math.isclose(q["z"] ** 2 + q["w"] ** 2, 1.0)

    ch, _, data = got["/daemon/counts"]
    counts = json.loads(data)
    assert sum(counts["x"]) == counts["team"] == 4 and counts["target"] == [1, 1, 1, 1]

    # the layout shipped in config/ draws what the live server advertises: the 3D panel's
    # topics, the counts plot's paths, the switch panel's topic (the link plot reads the
    # recording's /daemon/link_stats)
    layout = json.loads((ROOT / "config/foxglove_layout.json").read_text())
    advertised = set(got["advertised"])
    panels = layout["configById"]
    assert set(panels["3D!flotilla-tank"]["topics"]) <= advertised
    assert {p["value"].split(".")[0] for p in panels["Plot!flotilla-counts"]["paths"]} <= advertised
    assert got["advertised"]["/foxglove/tasks"]["schemaName"] == "foxglove.SceneUpdate"
    assert panels["RawMessages!flotilla-switch"]["topicPath"] in advertised
    assert got["advertised"]["/foxglove/tf"]["schemaName"] == "foxglove.FrameTransforms"

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(layout["layout"])) == sorted(panels)
