"""Cost of one Boat.step() on each onboard runtime (CPython, unix MicroPython, wasm MicroPython).

Each step gets one radio frame first (cycling: a signed pose relay, a signed
station heartbeat, a signed go command), the control law runs every step
(50 ms clock steps) and telemetry once a second, as on a boat at 20 Hz.
Prints microseconds per step and the ratio to CPython measured in this run;
a board keeps up while the figure stays well under 50,000 us.
"""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from drivers.mavlink import dialect  # noqa: E402
from drivers.mavlink import messages as P  # noqa: E402
from drivers.xbee import frames as XF  # noqa: E402
from scenarios import runtimes  # noqa: E402

KEY = bytes(range(32))
STEPS = 3000


def frames():
    mav = dialect().MAVLink(None, srcSystem=255, srcComponent=190)
    mav.signing.secret_key = KEY
    mav.signing.sign_outgoing = True
    out = []
    for i, msg in enumerate([P.pose_relay_messages({3: (1.0, 1.2, 0.3), 4: (2.0, 1.0, 0.0)}, 1)[0],
                             P.gcs_heartbeat(), P.go_command(3, 1, 1.5, 1.0, 0.25)]):
        mav.seq = i
        out.append(XF.encode_frame(XF.rx64_packet(0x0013A20040000001, msg.pack(mav)), escaped=True).hex())
    return out


def main():
    runtimes.ensure_table()
    req = [{"op": "bench", "steps": STEPS, "frames": frames(), "sysid": 3, "key": KEY.hex()}]
    results = {}
    for rt in runtimes.RUNTIMES:
        rc, out, err = runtimes.run_script(rt, runtimes.HOST / "codec_check.py", json.dumps(req).encode())
        if rc != 0:
            print(f"{rt}: failed: {(out + err).decode(errors='replace')[-500:]}")
            return 1
        results[rt] = json.loads(out)[0]
    base = results["cpython"]
    for rt, us in results.items():
        print(f"{rt:18s} {us:9.1f} us/step  ({us / base:5.2f}x CPython)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
