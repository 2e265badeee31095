"""Boat agents (hil_tests/agents): the same boat behind one interface on five kinds.

- every kind starts and says what it runs on; the WebAssembly port is the
  32-bit one (and an agent refuses a port of the wrong width);
- one scripted byte stream (station heartbeat 1 Hz, poses 20 Hz on a
  prescribed path, a go command, an e-stop) gives the same UART bytes,
  motors, pulses and states on host, cpython, micropython and wasm; the
  firmware agrees on the motors (a few steps later: its bytes arrive at
  57,600 baud) and on the states it reports in its telemetry;
- pulse_us is the per-mille command's pulse on every kind;
- the firmware's pulses are read at the pins: none before fb_motors_init,
  none from a build whose pins 9/10 are never made outputs;
- resets (the watchdog) are visible; the UART through the pty and in the
  lock-step lines give the same boat;
- step_many equals stepping one by one.
"""

import math
import re
import shutil
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from drivers.mavlink import messages as P
from hil_tests import agents as A
from hil_tests.agents import base, process
from scenarios.harness import FAILSAFES, STATES, GroundStation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "sim"))
import fwsim  # noqa: E402

SYSID = 3
DT_MS = 10
STEPS = 800                 # 8 s of boat time
GO_AT_MS, ESTOP_AT_MS = 1500, 6000
PY_KINDS = ("host", "cpython", "micropython", "wasm")
POSE_HOLD_MS = 500          # the scripted pose moves every 0.5 s (steady commands between)
FW_LAG_STEPS = range(0, 6)  # the firmware hears each frame after its UART time
FW_STEADY_STEPS = 3         # a command unchanged this long on both boats is a settled one
FW_PERMILLE = 10            # float32 guidance and 2 us (5 per mille) PWM steps vs the boat's floats


def script(steps=STEPS, sysid=SYSID):
    """rx bytes per 10 ms step; poses follow a prescribed path (not the boat's
    motors), so every agent gets the very same bytes; the pose moves every
    POSE_HOLD_MS, so that the boats' commands settle in between."""
    gs = GroundStation()
    out = []
    for k in range(steps):
        t = k * DT_MS
        rx = b""
        if t % 1000 == 0:
            rx += gs.frame(P.gcs_heartbeat())[0]
        if t % 50 == 0:
            s = (t - t % POSE_HOLD_MS) / 1000.0
            pose = (0.5 + 0.1 * s, 0.5 + 0.05 * s, 0.3 * math.sin(s))
            for m in P.pose_relay_messages({sysid: pose}, t // 50):
                rx += gs.frame(m)[0]
        if t == GO_AT_MS:
            rx += gs.frame(P.go_command(sysid, 1, 2.0, 1.5, 0.25))[0]
        if t == ESTOP_AT_MS:
            rx += gs.frame(P.estop_command(sysid))[0]
        out.append(rx)
    return out


def play(agent, rxs):
    try:
        info = agent.start()
        return info, [agent.step(DT_MS, rx) for rx in rxs]
    finally:
        agent.close()


@lru_cache(maxsize=None)
def run(kind):
    return play(A.make_agent(kind, system_id=SYSID), script())


def motors(outs):
    return np.array([(o.left, o.right) for o in outs])


def reported_states(outs):
    """(state, failsafe) sequence in the boat's own heartbeats and statuses, changes only."""
    gs = GroundStation()
    seq = []
    for o in outs:
        for m in gs.decode(o.tx):
            if m.get_type() == "HEARTBEAT":
                st = P.decode_custom_mode(m.custom_mode)
                item = (st[0], st[2])
            elif m.get_type() == "FLOTILLA_BOAT_STATUS":
                item = (m.state, m.failsafe)
            else:
                continue
            if not seq or seq[-1] != item:
                seq.append(item)
    assert not gs.bad_frames
    return seq


# ----------------------------------------------------------------------------- start

@pytest.mark.parametrize("kind", A.KINDS)
def test_every_kind_starts_and_reports_its_runtime(kind):
    info, outs = run(kind)
    want = {"host": ("cpython", 64), "cpython": ("cpython", 64), "micropython": ("micropython", 64),
            "wasm": ("micropython", 32), "firmware": ("simavr", 16)}[kind]
    assert (info["runtime"], info["maxsize_bits"]) == want
    assert info["kind"] == kind
    assert len(outs) == STEPS and sum(len(o.tx) for o in outs) > 0   # it answered the station


def test_an_agent_refuses_a_port_of_the_wrong_width(monkeypatch):
    monkeypatch.setitem(process.EXPECT_BITS, "micropython-unix", 32)
    agent = A.make_agent("micropython")
    with pytest.raises(A.AgentError, match="64-bit, expected the 32-bit port"):
        agent.start()
    agent.close()


def test_misuse_fails_fast_with_one_line():
    with pytest.raises(A.AgentError, match="unknown agent kind 'mpy'"):
        A.make_agent("mpy")
    with pytest.raises(A.AgentError, match="system id"):
        A.make_agent("host", system_id=0)
    agent = A.make_agent("host")
    agent.start()
    with pytest.raises(A.AgentError, match="dt_ms must be an int"):
        agent.step(10.0, b"")
    with pytest.raises(A.AgentError, match="rx must be bytes"):
        agent.step(10, "text")
    with pytest.raises(A.AgentError, match="2 agents but 1 rx"):
        A.step_many([agent, agent], 10, [b""])


def test_pwm_constants_are_the_boats():
    text = (ROOT / "onboard" / "flotboat" / "config.py").read_text()
    cfg = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\w+) = const\((-?\d+)\)", text, re.M)}
    for name in ("PWM_NEUTRAL_US", "PWM_SPAN_US", "MAX_THRUST_PERMILLE"):
        assert getattr(base, name) == cfg[name] == fwsim.config_constants()[name], name


# ----------------------------------------------------------------------------- agreement

@pytest.mark.parametrize("kind", PY_KINDS[1:])
def test_python_kinds_give_the_same_bytes_motors_and_states(kind):
    _, ref = run("host")
    _, outs = run(kind)
    assert [o.tx for o in outs] == [o.tx for o in ref]
    assert (motors(outs) == motors(ref)).all()
    assert [(o.state, o.failsafe) for o in outs] == [(o.state, o.failsafe) for o in ref]
    assert all(base.pulses_equal(o.pulse_us, r.pulse_us) for o, r in zip(outs, ref))


def test_the_script_exercises_the_boat():
    """The stream drives the motors both ways, then the e-stop stops them."""
    _, ref = run("host")
    m = motors(ref)
    go, stop = GO_AT_MS // DT_MS, ESTOP_AT_MS // DT_MS
    assert (m[:go] == 0).all()
    assert (m[go + 10:stop] != 0).any(axis=1).all()
    assert len({tuple(r) for r in m[go:stop]}) > 3   # the command follows the moving pose
    assert (m[stop + 1:] == 0).all()
    states = [s for s, _ in reported_states(ref)]
    assert STATES["go"] in states and states[-1] == STATES["estop"]


def test_firmware_agrees_on_motors_and_states():
    _, ref = run("host")
    _, fw = run("firmware")
    h, f = motors(ref), motors(fw)
    # settled commands (unchanged for a few steps on both boats) agree within rounding
    k = FW_STEADY_STEPS
    steady = [i for i in range(k, STEPS)
              if (h[i - k:i + 1] == h[i]).all() and (f[i - k:i + 1] == f[i]).all() and h[i].any()]
    diff = np.abs(f[steady] - h[steady]).max()
    print(f"firmware motors: {len(steady)} settled steps, largest difference {diff} per mille")
    assert len(steady) >= 30 and diff <= FW_PERMILLE
    # on and off at the same steps, a few steps later (its bytes take UART time)
    n = STEPS - max(FW_LAG_STEPS)
    onoff = {lag: int(((f[lag:lag + n] != 0).any(axis=1) != (h[:n] != 0).any(axis=1)).sum())
             for lag in FW_LAG_STEPS}
    assert min(onoff.values()) == 0, onoff
    # the firmware reports as soon as it hears the station's heartbeat, while the
    # first pose relay is still on its way through the UART: a pose_lost report first
    fw_states = reported_states(fw)
    assert fw_states[0] == (STATES["failsafe"], FAILSAFES["pose_lost"])
    assert fw_states[1:] == reported_states(ref)


# ----------------------------------------------------------------------------- pulses

@pytest.mark.parametrize("kind", A.KINDS)
def test_pulse_is_the_per_mille_command(kind):
    _, outs = run(kind)
    for o in outs:
        want = (A.permille_to_pulse_us(o.left), A.permille_to_pulse_us(o.right))
        if kind == "firmware":   # 2 us steps of OCR1x: within one step of the command's pulse
            assert all(abs(p - w) <= 2.0 for p, w in zip(o.pulse_us, want)), (o.left, o.right, o.pulse_us)
        else:
            assert o.pulse_us == want, (o.left, o.right, o.pulse_us)
    assert {o.pulse_us for o in outs} != {(1500.0, 1500.0)}


def test_permille_to_pulse_follows_hw_machine():
    # floor division like MicroPython's hw_machine.Motor, clamped at +-1000
    assert A.permille_to_pulse_us(0) == 1500.0
    assert A.permille_to_pulse_us(-1) == 1499.0
    assert A.permille_to_pulse_us(1) == 1500.0
    assert A.permille_to_pulse_us(1000) == 1900.0 and A.permille_to_pulse_us(1500) == 1900.0
    assert A.permille_to_pulse_us(-1001) == 1100.0


def test_firmware_pulses_at_boot_come_with_the_timer():
    """Before setup() runs fb_motors_init the pins carry nothing; after it 1.5 ms at 50 Hz."""
    runner = fwsim.FirmwareRunner(uart="stdio")
    runner.start(SYSID)
    try:
        # 10 us after reset: still in the C runtime (Arduino's init() and setup() not yet run)
        early = fwsim.parse_reply(" ".join(runner._ask("run 10 0")))
        later = runner.step(100, b"")
    finally:
        runner.close()
    assert early["sim_us"] == 10 and early["ocr"] == (0, 0)
    assert all(math.isnan(p) for p in early["pulse_us"])
    assert later.pulse_us == (1500.0, 1500.0) and later.period_us == (20000.0, 20000.0)


# (what is poked after boot, (D9 high us, D10 high us)); the firmware sets mode 10,
# TOP = ICR1 = 10,000, clk/8, COM1A/COM1B non-inverting, OCR1A = OCR1B = 750, DDRB bits 1, 2
DDRB, PORTB, PRR, TCCR1A, TCCR1B = 0x24, 0x25, 0x64, 0x80, 0x81
NAN = float("nan")
PIN_CASES = {
    "as set up": ({}, (1500.0, 1500.0)),
    "COM1A off: D9 is a plain output (PORTB)": ({TCCR1A: 0x22, PORTB: 0x02}, (NAN, 1500.0)),
    "COM1x off, pins driven high by PORTB": ({TCCR1A: 0x02, PORTB: 0x06}, (NAN, NAN)),
    "D10 an input": ({DDRB: 0x02}, (1500.0, NAN)),
    "Timer1 stopped (CS1x = 0)": ({TCCR1B: 0x10}, (NAN, NAN)),
    "Timer1 powered down (PRR.PRTIM1)": ({PRR: 0x08}, (NAN, NAN)),
    "clk/64: pulses 8x longer": ({TCCR1B: 0x13}, (12000.0, 12000.0)),
    "COM1B inverting": ({TCCR1A: 0xB2}, (1500.0, 18500.0)),
    "fast PWM, TOP = ICR1 (mode 14): OCR + 1 ticks": ({TCCR1A: 0xA2, TCCR1B: 0x1A}, (751.0, 751.0)),
    "COM1A = 1 in mode 10: disconnected": ({TCCR1A: 0x62}, (NAN, 1500.0)),
}


@pytest.mark.parametrize("case", PIN_CASES)
def test_pins_follow_the_waveform_generator(case):
    pokes, want = PIN_CASES[case]
    agent = A.make_agent("firmware")
    agent.start()
    try:
        agent.step(200, b"")
        for addr, value in pokes.items():
            agent.runner._ask(f"poke {addr} {value:02x}")
        got = agent.step(10, b"").pulse_us
    finally:
        agent.close()
    assert base.pulses_equal(got, want), (case, got)


@lru_cache(maxsize=None)
def no_pinmode_elf(tmp_root):
    """The firmware built with the pinMode(9/10, OUTPUT) calls deleted (a copy of the sources)."""
    tmp = Path(tmp_root)
    sketch, build = tmp / "flotboat", tmp / "build"
    shutil.copytree(ROOT / "firmware" / "flotboat", sketch)
    src = (sketch / "motors.cpp").read_text()
    patched = re.sub(r"^\s*pinMode\(FB_(LEFT|RIGHT)_MOTOR_PIN, OUTPUT\);\n", "", src, flags=re.M)
    assert patched.count("pinMode") == 0 and src.count("pinMode") == 2
    (sketch / "motors.cpp").write_text(patched)
    build.mkdir()
    for part in ("core", "core.a", "mavlink"):   # reuse what does not change (mtimes kept)
        src_p = fwsim.BUILD / part
        (shutil.copytree if src_p.is_dir() else shutil.copy2)(src_p, build / part)
    proc = subprocess.run(["make", "-s", "-C", str(ROOT / "firmware"), f"SKETCH={sketch}",
                           f"BUILD={build}", f"PYTHON={sys.executable}", str(build / "flotboat.elf")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return build / "flotboat.elf"


def test_firmware_without_pinmode_drives_no_pulses(tmp_path_factory):
    elf = no_pinmode_elf(str(tmp_path_factory.mktemp("nopinmode")))
    rxs = script(steps=300)
    _, real = play(A.make_agent("firmware"), rxs)
    _, bare = play(A.make_agent("firmware", elf=elf), rxs)
    # the registers are the same (Timer1 runs, OCR1x move) ...
    assert [o.extra["ocr"] for o in bare] == [o.extra["ocr"] for o in real]
    assert any(o.extra["ocr"] != (750, 750) for o in bare)
    # ... but the pins are inputs: no pulses, and so no thrust at all
    assert all(math.isnan(p) for o in bare for p in o.pulse_us)
    assert (motors(bare) == 0).all()
    assert all(not math.isnan(p) for o in real[20:] for p in o.pulse_us)


# ----------------------------------------------------------------------------- resets, UART paths

def _hang_elf(tmp):
    """A program that enables a 60 ms watchdog and never resets it."""
    c = Path(tmp) / "hang.c"
    c.write_text("#include <avr/wdt.h>\nint main(void)\n{\n    wdt_enable(WDTO_60MS);\n    for (;;)\n"
                 "        ;\n}\n")
    elf = Path(tmp) / "hang.elf"
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-DF_CPU=8000000L", "-Os", "-o", str(elf), str(c)],
                   check=True)
    return elf


def test_watchdog_resets_are_reported(tmp_path):
    agent = A.make_agent("firmware", elf=_hang_elf(tmp_path))
    agent.start()
    try:
        first = agent.step(50, b"")     # within the 60 ms
        after = agent.step(20, b"")     # past it
        later = agent.step(930, b"")
    finally:
        agent.close()
    assert first.extra["resets"] == 0
    assert after.extra["resets"] == 1 and after.extra["reset_mcusr"] & fwsim.WDRF
    # after a watchdog reset the WDT stays on at its shortest period (16 ms), as on the chip
    assert later.extra["resets"] >= 50


def test_the_real_firmware_never_resets():
    _, outs = run("firmware")
    assert outs[-1].extra["resets"] == 0


def test_pty_and_stdio_uart_give_the_same_boat():
    rxs = script(steps=300)
    _, pty = play(A.make_agent("firmware", uart="pty"), rxs)
    _, fw = run("firmware")
    assert [o.tx for o in pty] == [o.tx for o in fw[:300]]
    assert [o.pulse_us for o in pty] == [o.pulse_us for o in fw[:300]]


# ----------------------------------------------------------------------------- step_many

def test_step_many_equals_one_by_one():
    kinds = ["host", "cpython", "micropython", "firmware", "firmware"]
    ids = [SYSID + i for i in range(len(kinds))]   # each boat its own stream
    rxs = [script(steps=200, sysid=i) for i in ids]
    solo = [play(A.make_agent(k, system_id=i), r)[1] for k, i, r in zip(kinds, ids, rxs)]
    group = [A.make_agent(k, system_id=i) for k, i in zip(kinds, ids)]
    try:
        for a in group:
            a.start()
        many = [A.step_many(group, DT_MS, [r[k] for r in rxs]) for k in range(200)]
    finally:
        for a in group:
            a.close()
    for i, kind in enumerate(kinds):
        got = [step[i] for step in many]
        assert [o.tx for o in got] == [o.tx for o in solo[i]], kind
        assert motors(got).tolist() == motors(solo[i]).tolist(), kind
        assert all(base.pulses_equal(g.pulse_us, s.pulse_us) for g, s in zip(got, solo[i])), kind
