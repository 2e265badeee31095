"""The pose relay carries the motion-capture frame number its poses came from (the dialect's
`frame`: "Motion-capture frame number modulo 65536; the same for every message of one relay
cycle"), not a count of relays."""

import bisect

from drivers.mavlink import dialect
from drivers.xbee import frames as XF
from drivers.xbee.decoder import FrameDecoder
from ground_station.mission.loader import load_mission
from hil_tests.world import LockstepWorld

FLEET = "config/missions/hil_fleet50.yaml"    # 50 boats: seven relay messages a cycle


def test_relay_frame_is_the_newest_mocap_frame_the_station_took():
    mission = load_mission(FLEET)
    with LockstepWorld(mission, seed=4, agents="host") as world:
        world.run(3.0)
        record = world.record
    taken = [(t, m["frame"]) for t, m in record.topic("/mocap/frame")]
    times = [t for t, _ in taken]
    dec, mav = FrameDecoder(), dialect().MAVLink(None)
    cycles = {}
    for t, m in record.topic("/uart"):
        if m["node"] != "station" or m["direction"] != "host_tx":
            continue
        for fr in dec.feed(bytes.fromhex(m["data"])):
            if not isinstance(fr, (XF.Tx64Request, XF.TxRequest)):
                continue
            for msg in mav.parse_buffer(fr.payload) or ():
                if msg.get_type() == "FLOTILLA_POSE_RELAY":
                    k = bisect.bisect_right(times, t) - 1      # the newest frame taken by then
                    assert k >= 0
                    assert msg.frame == taken[k][1] & 0xFFFF, (t, msg.frame, taken[k])
                    cycles.setdefault(t, set()).add(msg.frame)
    assert len(cycles) > 10                                     # 5 Hz for about 3 s
    assert all(len(f) == 1 for f in cycles.values())            # one frame number a cycle
    frames = [next(iter(f)) for _, f in sorted(cycles.items())]
    steps = {b - a for a, b in zip(frames, frames[1:])}
    # 120 Hz mocap, 5 Hz relay: 24 frames a cycle, give or take the one the delivery
    # latency moves across a 10 ms step (a relay counter would step by 1)
    assert steps <= {23, 24, 25} and 24 in steps, steps
