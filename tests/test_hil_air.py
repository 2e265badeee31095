"""The lockstep air: UART sampling, CSMA-CA, ACKs and retries, misconfiguration, faults, seeds."""

import random

import numpy as np
import pytest

from drivers.xbee import airtime as A
from drivers.xbee import frames as fr
from drivers.xbee.decoder import FrameDecoder
from hil_tests.air import Air, AirError, UartLine, exact_pair

GS = 0x0013A20040A1B2C0
B1 = 0x0013A20040A1B2C1
B2 = 0x0013A20040A1B2C2
NOBODY = 0x0013A200400000FF
DATA = bytes(random.Random(8).randrange(256) for _ in range(600))


def tx64(fid, dest, payload, escaped=True):
    return fr.encode_frame(fr.tx64_request(fid, dest, payload), escaped)


def frames(module, t_us, escaped=True):
    return FrameDecoder(escaped=escaped).feed(module.host_read(t_us))


def log_air(seed=1, **kw):
    log = []
    air = Air(rng=np.random.default_rng(seed), record=lambda k, t, f: log.append((k, t, f)), **kw)
    return air, log


# -- UART ---------------------------------------------------------------------

def _through(tx_baud, rx_baud, bit_level):
    line = UartLine(tx_baud, rx_baud)
    if bit_level:
        line.exact = False
    line.write(0, DATA[:300])
    line.write(40_000, DATA[300:])
    line.decode(1e9)
    return line.read(1e9), line


@pytest.mark.parametrize("tx_baud,rx_baud", [(58824, 57600), (57600, 58824), (57600, 57600)])
def test_fio_baud_pair_is_byte_exact_bit_by_bit(tx_baud, rx_baud):
    # the Fio: 8 MHz / (8 * (16 + 1)) = 58,824 baud for 57,600 requested (U2X)
    got, line = _through(tx_baud, rx_baud, bit_level=True)
    assert got == DATA and line.framing_errors == 0
    assert exact_pair(tx_baud, rx_baud)


@pytest.mark.parametrize("tx_baud,rx_baud", [(57600, 115200), (115200, 57600), (57600, 55296),
                                             (57600, 54720)])
def test_a_bad_baud_pair_corrupts(tx_baud, rx_baud):
    got, line = _through(tx_baud, rx_baud, bit_level=False)
    assert not line.exact
    assert got != DATA and line.framing_errors > 0


def test_exact_shortcut_equals_the_bit_model_in_bytes_and_times():
    for rx in (57600, 58824, 56500):
        fast, a = _through(57600, rx, bit_level=False)
        slow, b = _through(57600, rx, bit_level=True)
        assert a.exact and fast == slow == DATA
        assert a.arrival_us == pytest.approx(b.arrival_us, abs=1e-6)
    # a byte is ready at its stop bit's last sample: ~9.6 bit times after its start edge
    _, line = _through(57600, 57600, bit_level=False)
    assert line.arrival_us[0] == pytest.approx((16 * 9 + 9) / 16 * 1e6 / 57600)
    gaps = np.diff(line.arrival_us[:300])        # 10 bit times, give or take the sampling phase
    assert np.all(np.abs(gaps - 10e6 / 57600) < 1e6 / 57600 / 16 + 1e-9)


def test_fio_host_talks_to_the_station_through_the_air_and_a_bad_host_baud_does_not():
    air = Air(rng=np.random.default_rng(1))
    gs = air.add_module(GS, name="station")
    boat = air.add_module(B1, name="boat1", host_baud=58824)
    bad = air.add_module(B2, name="boat2", host_baud=115200)
    boat.host_write(0, tx64(1, GS, b"boat1 status"))
    bad.host_write(0, tx64(1, GS, b"boat2 status"))
    air.advance(50_000)
    got = frames(gs, 50_000)
    assert [(f.source64, f.payload) for f in got] == [(B1, b"boat1 status")]
    assert frames(boat, 50_000) == [fr.TxStatus802(1, 0)]
    assert bad.stats()["uart"]["host_to_module"]["framing_errors"] > 0


# -- MAC timing, ACKs, retries ------------------------------------------------

def test_unicast_is_acked_with_status_0_at_the_mac_time():
    air, log = log_air()
    gs = air.add_module(GS, name="station")
    boat = air.add_module(B1, name="boat1")
    payload = bytes(40)
    gs.host_write(0, tx64(7, B1, payload))
    air.advance(100_000)
    assert frames(gs, 100_000) == [fr.TxStatus802(7, 0)]
    assert [f.payload for f in frames(boat, 100_000)] == [payload]
    (_, t_done, f), = [e for e in log if e[0] == "tx_done"]
    frame_us = A.frame_us(len(payload) + 23)               # 64-bit src and dest, PAN compressed
    # RN = 0: CCA at once, turnaround, frame, turnaround, ACK
    assert f["latency_us"] == A.CCA_US + A.TURNAROUND_US + frame_us + A.TURNAROUND_US + A.ACK_US
    ch = air.stats()["channels"][12]
    assert ch["acks"] == 1 and ch["busy_us"]["ack"] == 352 and ch["busy_us"]["data_unicast"] == frame_us


def test_unicast_to_nobody_fails_0x01_after_three_mac_retries():
    air, log = log_air()
    gs = air.add_module(GS, name="station")
    gs.host_write(0, tx64(9, NOBODY, bytes(10)))
    air.advance(1_000_000)
    assert frames(gs, 1_000_000) == [fr.TxStatus802(9, 0x01)]
    mac = gs.stats()["mac"]
    assert (mac["sent"], mac["mac_retries"], mac["no_ack"]) == (4, 3, 1)
    (_, _, f), = [e for e in log if e[0] == "tx_done"]
    attempt = A.CCA_US + A.TURNAROUND_US + A.frame_us(10 + 23) + A.ACK_WAIT_US
    assert f["latency_us"] == 4 * attempt and f["retries"] == 3


def test_xbee_retries_multiply_the_mac_retries_and_end_in_0x21():
    air = Air(rng=np.random.default_rng(2))
    gs = air.add_module(GS, name="station", rr=2, mm=0)
    gs.host_write(0, tx64(3, NOBODY, b"x"))
    air.advance(2_000_000)
    assert frames(gs, 2_000_000) == [fr.TxStatus802(3, 0x21)]
    mac = gs.stats()["mac"]
    assert mac["sent"] == 3 * 4 and mac["app_retries"] == 2


def test_broadcast_has_no_ack_and_rr_sends_rr_plus_2_copies_filtered_at_the_receiver():
    air = Air(rng=np.random.default_rng(3))
    gs = air.add_module(GS, name="station", rr=1, mm=0)
    b1 = air.add_module(B1, name="boat1", mm=0)
    b2 = air.add_module(B2, name="boat2", mm=0)
    gs.host_write(0, tx64(4, fr.BROADCAST64, b"pose"))
    air.advance(200_000)
    assert frames(gs, 200_000) == [fr.TxStatus802(4, 0)]
    for b in (b1, b2):
        (rx,) = frames(b, 200_000)
        assert rx.payload == b"pose" and rx.broadcast
        assert b.stats()["mac"]["duplicates"] == 2
    ch = air.stats()["channels"][12]
    assert ch["frames"] == 3 and ch["acks"] == 0
    assert ch["busy_us"]["data_broadcast"] == 3 * A.frame_us(4 + 17)   # broadcast dest 0xFFFF: 2 bytes


def test_csma_first_backoff_is_uniform_over_2_to_the_rn_slots():
    air, log = log_air(seed=5)
    gs = air.add_module(GS, name="station", rn=3)
    air.add_module(B1, name="boat1")
    n = 1600
    for i in range(n):
        gs.host_write(i * 10_000, tx64(0, fr.BROADCAST64, bytes(20)))
        air.advance(i * 10_000 + 9_999)
    fixed = A.CCA_US + A.TURNAROUND_US + A.frame_us(20 + 17)
    slots = [(f["latency_us"] - fixed) / A.UNIT_BACKOFF_US for k, _, f in log if k == "tx_done"]
    assert len(slots) == n and all(abs(s - round(s)) < 1e-6 for s in slots)
    slots = [round(s) for s in slots]
    counts = np.bincount(np.array(slots, dtype=int), minlength=8)
    assert len(counts) == 8                                  # 0 .. 7, never 8
    assert counts.min() > n / 8 * 0.75 and counts.max() < n / 8 * 1.25
    assert np.mean(slots) * A.UNIT_BACKOFF_US == pytest.approx(A.mean_first_backoff_us(3), rel=0.08)


@pytest.mark.parametrize("rn,rate", [(3, 1 / 8), (2, 1 / 4), (0, 1.0)])
def test_two_simultaneous_broadcasts_collide_when_their_backoffs_coincide(rn, rate):
    air = Air(rng=np.random.default_rng(11))
    a = air.add_module(B1, name="a", rn=rn)
    b = air.add_module(B2, name="b", rn=rn)
    listener = air.add_module(GS, name="gs")
    n = 800
    for i in range(n):
        t = i * 20_000
        a.host_write(t, tx64(0, fr.BROADCAST64, b"A" * 30))
        b.host_write(t, tx64(0, fr.BROADCAST64, b"B" * 30))
        air.advance(t + 19_999)
    ch = air.stats()["channels"][12]
    collided_pairs = ch["collided"] / 2
    assert collided_pairs / n == pytest.approx(rate, abs=0.04 if rate < 1 else 0)
    heard = len(frames(listener, air.now_us))
    assert heard == 2 * n - ch["collided"]


# -- module settings ------------------------------------------------------------

def test_transparent_module_sends_api_frames_as_raw_data_and_gives_raw_data():
    air = Air(rng=np.random.default_rng(1))
    gs = air.add_module(GS, name="station")
    boat = air.add_module(B1, name="boat1", api_mode=0)          # DH:DL default broadcast
    wire = tx64(1, GS, b"status")
    boat.host_write(0, wire)
    at = fr.encode_frame(fr.at_command(5, "SH"), True)
    boat.host_write(1_000, at)
    air.advance(100_000)
    gs.host_write(100_000, tx64(2, B1, b"go to t2"))       # not at once: RN=0 would collide
    air.advance(200_000)
    got = frames(gs, 200_000)
    rx = [f for f in got if isinstance(f, fr.Rx64Packet)]
    assert b"".join(f.payload for f in rx) == wire + at           # the API frame as data, no AT answer
    assert fr.TxStatus802(2, 0) in got
    raw = boat.host_read(200_000)
    assert raw == b"go to t2" and FrameDecoder().feed(raw) == []    # no RX frame for the host


def test_module_with_a_16_bit_address_is_heard_as_rx16():
    air = Air(rng=np.random.default_rng(1))
    gs = air.add_module(GS, name="station")
    boat = air.add_module(B1, name="boat1", my16=0x0001)
    boat.host_write(0, tx64(1, GS, b"hb"))
    air.advance(50_000)
    (rx,) = frames(gs, 50_000)
    assert isinstance(rx, fr.Rx16Packet) and rx.source16 == 0x0001
    # 16-bit source: 6 bytes shorter on the air
    assert air.stats()["channels"][12]["busy_us"]["data_unicast"] == A.frame_us(2 + 17)


@pytest.mark.parametrize("other", [{"pan_id": 0x1234}, {"channel": 0x0F}])
def test_wrong_pan_or_channel_hears_nothing(other):
    air = Air(rng=np.random.default_rng(1))
    gs = air.add_module(GS, name="station")
    boat = air.add_module(B1, name="boat1", **other)
    gs.host_write(0, tx64(1, B1, b"go") + tx64(0, fr.BROADCAST64, b"pose"))
    air.advance(500_000)
    assert boat.host_read(500_000) == b""
    assert fr.TxStatus802(1, 0x01) in frames(gs, 500_000)


def test_at_commands_and_payload_limit():
    air = Air(rng=np.random.default_rng(1))
    gs = air.add_module(GS, name="station", node_id="GS")
    gs.host_write(0, fr.encode_frame(fr.at_command(1, "NI"), True)
                  + fr.encode_frame(fr.at_command(2, "AP"), True) + tx64(3, B1, bytes(101)))
    air.advance(50_000)
    got = frames(gs, 50_000)
    assert got[0].data == b"GS" and got[1].data == b"\x02"
    assert got[2] == fr.TxStatus802(3, 0x74)


# -- faults ------------------------------------------------------------------

def _stream(air, src, dst, n, period_us=5_000):
    for i in range(n):
        src.host_write(i * period_us, tx64(0, fr.BROADCAST64, bytes([i % 256, i // 256])))
        air.advance(i * period_us + period_us - 1)
    air.advance(air.now_us + 50_000)
    return [f.payload[0] + 256 * f.payload[1] for f in frames(dst, air.now_us)]


def test_random_loss_rate():
    air = Air(rng=np.random.default_rng(4), loss=0.3)
    a, b = air.add_module(B1, name="a"), air.add_module(B2, name="b")
    got = _stream(air, a, b, 1000)
    assert 0.25 < 1 - len(got) / 1000 < 0.35
    assert b.stats()["mac"]["lost"] == 1000 - len(got)


def test_burst_loss_comes_in_runs():
    air = Air(rng=np.random.default_rng(4))
    a, b = air.add_module(B1, name="a"), air.add_module(B2, name="b")
    air.add_fault("burst_loss", node="b", p_enter=0.05, p_leave=0.2)
    got = set(_stream(air, a, b, 4000))
    lost = np.array([i not in got for i in range(4000)])
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0])))[::2]
    assert lost.mean() == pytest.approx(0.05 / 0.25, abs=0.05)
    assert runs.mean() == pytest.approx(1 / 0.2, rel=0.25)     # Bernoulli loss would give ~1.25


def test_link_down_window_corruption_and_latency():
    air = Air(rng=np.random.default_rng(4))
    a, b = air.add_module(B1, name="a"), air.add_module(B2, name="b")
    air.add_fault("link_down", node="b", start_s=1.0, end_s=2.0)
    got = _stream(air, a, b, 600)                               # one every 5 ms for 3 s
    assert got == [i for i in range(600) if not 200 <= i < 400]

    air = Air(rng=np.random.default_rng(4), corrupt=1.0)
    a, b = air.add_module(B1, name="a"), air.add_module(B2, name="b")
    assert _stream(air, a, b, 10) == [] and b.stats()["mac"]["corrupted"] == 10

    for latency in (0.0, 0.25):
        air = Air(rng=np.random.default_rng(4), latency_s=latency)
        a, b = air.add_module(B1, name="a"), air.add_module(B2, name="b")
        a.host_write(0, tx64(0, fr.BROADCAST64, b"x"))
        air.advance(1_000_000)
        assert b.host_read(1_000_000)
        first = b.to_host.arrival_us[0]
        if latency == 0:
            base = first
    assert first - base == pytest.approx(250_000)


# -- determinism ---------------------------------------------------------------

def _busy_run(seed):
    air = Air(rng=np.random.default_rng(seed), loss=0.1)
    mods = [air.add_module(0x0013A20040A1B200 + i, name=f"n{i}", rn=3) for i in range(4)]
    out = []
    for step in range(300):
        t = step * 8_000
        for i, m in enumerate(mods):
            m.host_write(t, tx64(step % 255 + 1, mods[(i + 1) % 4].address64, bytes([i, step % 256]) * 10))
        air.advance(t + 7_999)
        out.append(b"".join(m.host_read(t + 7_999) for m in mods))
    return b"".join(out), air.stats()


def test_same_seed_is_bit_identical_and_another_seed_differs():
    a, sa = _busy_run(21)
    b, sb = _busy_run(21)
    c, sc = _busy_run(22)
    assert a == b and sa == sb
    assert a != c
    assert sa["channels"][12]["collided"] > 0 and sa["channels"][12]["frames"] > 900


def test_serial_endpoint_and_misuse():
    air = Air(rng=np.random.default_rng(1))
    gs = air.add_module(GS, name="station")
    boat = air.add_module(B1, name="boat1")
    ser = gs.serial()
    air.advance(1_000)
    wire = tx64(1, B1, b"hi")
    assert ser.write(wire) == len(wire)
    assert ser.in_waiting == 0
    air.advance(30_000)
    assert ser.in_waiting == 7 and ser.read(3) + ser.read(100) == fr.encode_frame(fr.tx_status_802(1, 0), True)
    assert [f.payload for f in FrameDecoder().feed(boat.serial().read(1000))] == [b"hi"]
    with pytest.raises(AirError, match="before the air's time"):
        boat.host_write(10_000, b"late")
    with pytest.raises(AirError, match="already on the air"):
        air.add_module(GS)
    with pytest.raises(AirError, match="channel 11..26"):
        air.add_module(B2, channel=5)
    with pytest.raises(ValueError, match="seeded"):
        Air(loss=0.1)


def test_uart_corrupt_garbles_bytes_on_one_nodes_line_both_ways_in_its_window():
    """uart_corrupt is noise on a node's UART, not on the air: in its window each byte to
    b's host is replaced with probability p (the decoder drops the frame and resyncs at the
    next one), and what b's host writes reaches b's module garbled (its frame checksum drops
    it); a's line and the times outside the window are clean."""
    air = Air(rng=np.random.default_rng(5))
    a, b = air.add_module(B1, name="a"), air.add_module(B2, name="b")
    air.add_fault("uart_corrupt", node="b", start_s=1.0, end_s=2.0, p=0.3)
    got = _stream(air, a, b, 600)                     # one every 5 ms for 3 s, to b
    assert [i for i in got if not 200 <= i < 400] == [i for i in range(600) if not 200 <= i < 400]
    assert len([i for i in got if 200 <= i < 400]) < 200 * 0.7 ** 16 * 4   # whole: 0.3 % of them
    hit = b.stats()["uart_corrupted"]
    to_b = b.stats()["uart"]["module_to_host"]["bytes_sent"]
    assert hit["to_host"] == pytest.approx(0.3 * to_b / 3, rel=0.15) and hit["to_module"] == 0
    assert a.stats()["uart_corrupted"] == {"to_module": 0, "to_host": 0}

    air = Air(rng=np.random.default_rng(5))
    a, b = air.add_module(B1, name="a"), air.add_module(B2, name="b")
    air.add_fault("uart_corrupt", node="b", start_s=0.0, end_s=0.5, p=0.3)
    for i in range(200):                              # b's host talks, 5 ms apart, for 1 s
        b.host_write(i * 5_000, tx64(0, fr.BROADCAST64, bytes([i])))
        air.advance(i * 5_000 + 4_999)
    air.advance(air.now_us + 50_000)
    heard = [f.payload[0] for f in frames(a, air.now_us)]
    assert [i for i in heard if i >= 100] == list(range(100, 200))
    assert len([i for i in heard if i < 100]) < 10 and b.stats()["uart_corrupted"]["to_module"] > 300
