"""Onboard switching in the firmware: fb_switching.cpp on the AVR (under simavr) against the
station's rate function and the MicroPython boat's draws, and the limits in config.h.

build/firmware/switch_check.elf (firmware/sim/switch_check.cpp, made by
``make -C firmware``) answers requests on its UART; flotsim runs it in
lock-step with the UART on stdio.
"""

import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers.mavlink import switching as SW

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "sim"))
sys.path.insert(0, str(Path(__file__).parent))
import fwsim  # noqa: E402
from test_onboard_switching import random_cases, reference_draws, run_check, station_rates  # noqa: E402

CHECK_ELF = fwsim.BUILD / "switch_check.elf"


class Avr:
    """The check program in flotsim --lockstep --uart-stdio: write a request, run until the reply is in."""

    def __init__(self):
        self.proc = subprocess.Popen([str(fwsim.FLOTSIM), "--lockstep", "--uart-stdio", str(CHECK_ELF)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout.readline().strip() == "uart stdio"
        self.t_us = 0
        self.rx_total = 0

    def ask(self, data, reply_len):
        self.proc.stdin.write(f"rx {data.hex()}\n")
        self.rx_total += len(data)
        out = b""
        while len(out) < reply_len:
            self.t_us += 20_000
            self.proc.stdin.write(f"run {self.t_us} {self.rx_total}\n")
            self.proc.stdin.flush()
            fields = self.proc.stdout.readline().split()
            assert fields and fields[0] == "at", fields
            if fields[-1] != "-":
                out += bytes.fromhex(fields[-1])
            assert self.t_us < 600_000_000, "the check program does not answer"
        assert len(out) == reply_len
        return out

    def close(self):
        self.proc.stdin.write("quit\n")
        self.proc.stdin.flush()
        self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def avr():
    a = Avr()
    yield a
    a.close()


def avr_rates(avr, table, x, task):
    req = bytes([ord("R"), len(x), len(table)])
    for a, b, kf, kr, beta in table:
        req += bytes([a, b]) + struct.pack("<fff", kf, kr, beta)
    req += bytes(x) + bytes([task])
    n = sum(task in (a, b) for a, b, *_ in table)
    out = avr.ask(req, 2 + 5 * n)
    assert out[:2] == bytes([ord("r"), n])
    return [(out[2 + 5 * k], struct.unpack("<f", out[3 + 5 * k:7 + 5 * k])[0]) for k in range(n)]


def test_firmware_rates_equal_the_stations_for_random_counts(avr):
    """float32 arithmetic on the AVR: within 1e-5 relative of the station's doubles
    (inputs are the float32 gains the boats receive), same neighbours in the same order."""
    rng = np.random.default_rng(11)
    worst = 0.0
    for table, x, task in random_cases(rng, 80):
        got = avr_rates(avr, table, x, task)
        want = station_rates(table, x, task)
        assert [j for j, _ in got] == [j for j, _ in want]
        for (_, g), (_, w) in zip(got, want):
            assert g == pytest.approx(w, rel=1e-5, abs=1e-9), (table, x, task)
            if w:
                worst = max(worst, abs(g - w) / w)
    print(f"worst relative difference AVR float32 vs station double: {worst:.2e}")


def test_firmware_draws_match_the_micropython_boat(avr):
    """Same xorshift32 states bit for bit; delays within float32 rounding of the
    doubles of the MicroPython boat: the whole millisecond (what schedules the switch)
    agrees for nearly every draw, and differs by at most 1 ms when it does not."""
    n = 200
    for seed, sysid, total in ((1, 1, 0.02), (0xFFFFFFFF, 254, 3.5), (123456789, 7, 0.08)):
        out = avr.ask(bytes([ord("D")]) + struct.pack("<I", seed) + bytes([sysid])
                      + struct.pack("<f", total) + bytes([n]), 1 + 8 * n)
        got = [struct.unpack("<If", out[1 + 8 * k:9 + 8 * k]) for k in range(n)]
        want = reference_draws(seed, sysid, SW._f32(total), n)
        assert [s for s, _ in got] == [s for s, _ in want]
        assert [d for _, d in got] == pytest.approx([d for _, d in want], rel=3e-6)
        ms = [(int(g), int(w)) for (_, g), (_, w) in zip(got, want)]
        off = [a - b for a, b in ms if a != b]
        assert all(abs(o) == 1 for o in off) and len(off) <= n // 20, off
    mpy = run_check("micropython-unix", [{"op": "draws", "seed": 1, "sysid": 1, "total": 0.02, "n": 5}])[0]
    assert [s for s, _ in mpy] == [s for s, _ in reference_draws(1, 1, 0.02, 5)]


def test_config_header_has_the_dialect_limits():
    cfg = fwsim.config_constants()
    assert cfg["SWITCH_MAX_TASKS"] == SW.MAX_TASKS and cfg["SWITCH_MAX_EDGES"] == SW.MAX_EDGES
    assert cfg["SWITCH_EDGES_PER_MESSAGE"] == SW.EDGES_PER_MESSAGE
    assert cfg["SWITCH_COUNTS_TIMEOUT_MS"] == SW.COUNTS_TIMEOUT_MS
    assert cfg["SWITCH_REPORT_REPEATS"] == SW.SWITCH_REPORT_REPEATS
    text = (ROOT / "onboard" / "flotboat" / "switching.py").read_text()
    assert f"MAX_DELAY_MS = const(1 << {int(math.log2(cfg['SWITCH_MAX_DELAY_MS']))})" in text
    json.dumps(cfg)   # plain integers
