"""How closely the firmware must follow the MicroPython boat on one scenario.

``firmware_agrees(fw, py)`` raises AssertionError (one line) at the first
difference beyond the tolerances below; tests/test_firmware_scenarios.py
and the boat's mutation testing (boat_mutants/) both call it.
"""

import numpy as np

from . import harness

STATE_CHANGE_S = 1.15       # one telemetry period + a step
ACK_TIME_S = 0.11           # two steps (bytes arrive at UART speed)
MOTOR_ONOFF_AGREE = 0.97    # fraction of steps with the same on/off decision
PATH_M = 0.08               # largest distance between the two boats' paths
MEAN_THRUST_PERMILLE = 25   # mean forward and turning thrust over the run

_MOVING = "moving"   # GO and CIRCLE: when the boat captures the circle depends on its path


def state_changes(trace):
    """[(t, (state, task, failsafe, last_command_seq))] at every change in the
    statuses, with GO and CIRCLE folded into one "moving" state."""
    out = []
    for t, m in trace.statuses:
        st = _MOVING if m.state in (harness.STATES["go"], harness.STATES["circle"]) else m.state
        key = (st, m.task, m.failsafe, m.last_command_seq)
        if not out or out[-1][1] != key:
            out.append((t, key))
    return out


def captures(trace):
    """{(task, last_command_seq): (time the status first says CIRCLE, end of that command)}."""
    out = {}
    ends = {}
    for t, m in trace.statuses:
        k = (m.task, m.last_command_seq)
        ends[k] = t
        if m.state == harness.STATES["circle"] and k not in out:
            out[k] = t
    return {k: (t, ends[k]) for k, t in out.items()}


def firmware_agrees(fw, py):
    """The firmware's trace ``fw`` tells the same story as the MicroPython boat's ``py``."""
    assert not fw.bad_boat_frames and not py.bad_boat_frames, \
        f"rejected boat frames: firmware {fw.bad_boat_frames}, micropython {py.bad_boat_frames}"

    # same story told by the telemetry: states, tasks, failsafes, accepted commands
    a, b = state_changes(fw), state_changes(py)
    assert [k for _, k in a] == [k for _, k in b], f"firmware {a}\nmicropython {b}"
    for (ta, ka), (tb, _) in zip(a[1:], b[1:]):
        assert abs(ta - tb) <= STATE_CHANGE_S, f"{ka} at {ta:.2f} s (firmware) vs {tb:.2f} s"

    # the circle captured after the same commands at about the same time (or,
    # in one run only, just before the next command came)
    ca, cb = captures(fw), captures(py)
    for k in set(ca) | set(cb):
        if k in ca and k in cb:
            assert abs(ca[k][0] - cb[k][0]) <= STATE_CHANGE_S, f"circle of {k}: {ca[k][0]:.2f} vs {cb[k][0]:.2f} s"
        else:
            t_cap, t_end = ca.get(k, cb.get(k))
            assert t_end - t_cap <= STATE_CHANGE_S, f"circle of {k} at {t_cap:.2f} s in one run only"

    # the same ACKs, in the same order, at about the same time
    acks = lambda tr: [(m.command, m.result, m.result_param2, m.target_system) for _, m in tr.acks]
    assert acks(fw) == acks(py), f"ACKs: firmware {acks(fw)}\nmicropython {acks(py)}"
    for (ta, _), (tb, _) in zip(fw.acks, py.acks):
        assert abs(ta - tb) <= ACK_TIME_S, f"ACK at {ta:.2f} s (firmware) vs {tb:.2f} s"

    # the same counters at the end
    last = lambda tr, f: getattr(tr.statuses[-1][1], f)
    for f in ("rx_dropped_xbee", "rx_bad_crc", "rx_bad_signature", "task", "last_command_seq"):
        assert last(fw, f) == last(py, f), f"{f}: firmware {last(fw, f)}, micropython {last(py, f)}"

    # motors on and off together; the boats take the same path
    fl, fr, pl, pr = (np.array(v) for v in (fw.left, fw.right, py.left, py.right))
    agree = float((((fl != 0) | (fr != 0)) == ((pl != 0) | (pr != 0))).mean())
    assert agree >= MOTOR_ONOFF_AGREE, f"motors on/off agree on {agree:.1%} of steps"
    gap = float(np.hypot(*(np.array(fw.pose) - np.array(py.pose))[:, :2].T).max())
    assert gap <= PATH_M, f"paths {gap:.3f} m apart"
    # and, over the whole run, the same mean forward and turning thrust
    for what, f, p in (("forward", fl + fr, pl + pr), ("turn", fr - fl, pr - pl)):
        assert abs(float(f.mean() - p.mean())) <= MEAN_THRUST_PERMILLE, \
            f"mean {what} thrust {f.mean() / 2:.0f} vs {p.mean() / 2:.0f} per mille"
