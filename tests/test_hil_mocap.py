"""The HIL's virtual motion capture: rate, noise, latency, faults, determinism, both modes."""

import math
import select
import time

import numpy as np
import pytest

from drivers.mocap import MocapBackendError, open_mocap
from drivers.mocap.hil import HilSource
from hil_tests.mocap import MocapError, VirtualMocap, wrap_angle
from hil_tests.mocap_faults import MocapFaultError, random_faults, validate_faults
from hil_tests.mocap_natnet import NatNetPublisher

IDS = (1, 2, 3)
STILL = np.array([[1.25, -0.5, 0.7], [2.0, 1.0, -3.0], [3.5, 0.25, math.pi]])
STEP_S = 0.01


def circles(t_s):
    """Three boats on 0.3 m circles (yaw unwrapped, growing past pi)."""
    w = 0.8
    ph = np.array([0.0, 2.0, 4.0])
    return np.column_stack([2.25 + 0.3 * np.cos(w * t_s + ph), 1.5 + 0.3 * np.sin(w * t_s + ph),
                            w * t_s + ph + math.pi / 2])


def make(seed=7, **kw):
    return VirtualMocap(IDS, np.random.default_rng(seed), **kw)


def run(vm, duration_s, poses=lambda t: STILL, step_s=STEP_S, polled_at=None):
    """Advance in lockstep; the frames the hil source delivered, in order."""
    src = open_mocap("hil", mocap=vm, server="ignored", rate_hz=999)   # mission keys are ignored
    src.connect()
    out = []
    for k in range(int(round(duration_s / step_s)) + 1):
        t = k * step_s
        vm.advance(t, poses(t))
        while (f := src.poll(0.0)) is not None:
            out.append(f)
            if polled_at is not None:
                polled_at.append(t)
    return out


def stamped(frames, lo, hi):
    return [f for f in frames if lo <= f.timestamp_s < hi]


# ------------------------------------------------------------ rate

def test_120_hz_over_10_s_then_60_hz_after_a_rate_change():
    frames = run(make(noise_position_m=0, noise_yaw_rad=0, latency_s=0), 10.0)
    assert len(stamped(frames, 0.0, 10.0)) == 1200
    assert [f.frame_number for f in frames] == list(range(len(frames)))
    assert np.allclose(np.diff([f.timestamp_s for f in frames]), 1 / 120, atol=1e-12)

    frames = run(make(faults=[{"at_s": 5.0, "kind": "rate", "rate_hz": 60}], latency_s=0), 10.0)
    assert len(stamped(frames, 0.0, 5.0)) == 600
    assert len(stamped(frames, 5.0, 10.0)) == 300
    late = [f.timestamp_s for f in stamped(frames, 5.0, 10.0)]
    assert np.allclose(np.diff(late), 1 / 60, atol=1e-12)
    assert [f.frame_number for f in frames] == list(range(len(frames)))    # no gap at the change


def test_rate_window_returns_to_the_base_rate():
    frames = run(make(faults=[{"at_s": 1.0, "until_s": 2.0, "kind": "rate", "rate_hz": 30}], latency_s=0), 3.0)
    assert len(stamped(frames, 1.0, 2.0)) == 30
    assert len(stamped(frames, 2.0, 3.0)) == 120


# ------------------------------------------------------------ noise

def test_noise_std_per_body_matches_the_setting():
    vm = make(noise_position_m={1: 0.001, 2: 0.0002, 3: 0.0}, noise_yaw_rad={1: 0.01, 2: 0.002, 3: 0.0})
    frames = run(vm, 10.0)
    for k, (sp, sy) in enumerate([(0.001, 0.01), (0.0002, 0.002)]):
        rb = IDS[k]
        x = np.array([f.poses[rb].x_m for f in frames]) - STILL[k, 0]
        y = np.array([f.poses[rb].y_m for f in frames]) - STILL[k, 1]
        yaw = wrap_angle(np.array([f.poses[rb].yaw_rad for f in frames]) - STILL[k, 2])
        assert len(x) > 1100
        for err, std in ((x, sp), (y, sp), (yaw, sy)):
            assert abs(err.mean()) < 4 * std / math.sqrt(len(err))
            assert err.std() == pytest.approx(std, rel=0.08)
    assert {(f.poses[3].x_m, f.poses[3].y_m, f.poses[3].yaw_rad) for f in frames} == {(3.5, 0.25, math.pi)}


def test_zero_noise_gives_the_exact_pose_and_interpolates_between_steps():
    frames = run(make(noise_position_m=0, noise_yaw_rad=0), 0.5)
    for f in frames:
        for k, rb in enumerate(IDS):
            p = f.poses[rb]
            assert (p.x_m, p.y_m, p.yaw_rad, p.t_s, p.valid) == (*STILL[k], f.timestamp_s, True)
    moving = run(make(noise_position_m=0, noise_yaw_rad=0), 2.0, poses=circles)
    wrapped = run(make(noise_position_m=0, noise_yaw_rad=0), 2.0,
                  poses=lambda t: np.column_stack([circles(t)[:, :2], wrap_angle(circles(t)[:, 2])]))
    assert len(wrapped) == len(moving)
    assert all(abs(wrap_angle(a.poses[rb].yaw_rad - b.poses[rb].yaw_rad)) < 1e-9     # yaw wrapped in the
               for a, b in zip(wrapped, moving) for rb in IDS)                       # input: still the short way
    off_grid = [f for f in moving if abs(f.timestamp_s / STEP_S - round(f.timestamp_s / STEP_S)) > 0.1]
    assert len(off_grid) > 100          # 120 Hz frames fall between the 10 ms physics steps
    for f in moving:
        truth = circles(f.timestamp_s)
        for k, rb in enumerate(IDS):
            p = f.poses[rb]
            # linear interpolation of a 0.24 m/s circle over 10 ms: chord error < 3e-6 m
            assert math.hypot(p.x_m - truth[k, 0], p.y_m - truth[k, 1]) < 3e-6
            assert abs(wrap_angle(p.yaw_rad - truth[k, 2])) < 1e-9
            assert -math.pi < p.yaw_rad <= math.pi


def test_noise_fault_changes_the_std_in_its_window_only():
    vm = make(noise_position_m=0.0, noise_yaw_rad=0.0,
              faults=[{"at_s": 2.0, "until_s": 7.0, "kind": "noise", "body": 2, "position_m": 0.005}])
    frames = run(vm, 9.0)
    x2 = np.array([f.poses[2].x_m for f in stamped(frames, 2.0, 7.0)]) - STILL[1, 0]
    assert x2.std() == pytest.approx(0.005, rel=0.1)
    assert all(f.poses[2].x_m == STILL[1, 0] for f in stamped(frames, 0, 2.0) + stamped(frames, 7.0, 9.0))
    assert all(f.poses[1].x_m == STILL[0, 0] for f in frames)
    assert all(f.poses[2].yaw_rad == STILL[1, 2] for f in frames)     # yaw_rad not given: unchanged


# ------------------------------------------------------------ latency

def test_latency_shifts_delivery_not_the_timestamp():
    seen_at = []
    frames = run(make(latency_s=0.05, faults=[{"at_s": 1.0, "until_s": 1.5, "kind": "latency", "latency_s": 0.2}]),
                 2.0, polled_at=seen_at)
    ref = run(make(latency_s=0.0), 2.0)
    n = len(frames)
    assert [f.timestamp_s for f in frames] == [f.timestamp_s for f in ref[:n]]      # same stamps
    assert [f.poses for f in frames] == [f.poses for f in ref[:n]]                  # same world
    for f, t in zip(frames, seen_at):
        lat = 0.2 if 1.0 <= f.timestamp_s < 1.5 else 0.05
        assert f.received_s >= f.timestamp_s + lat - 1e-12
        assert t >= f.received_s and t - STEP_S < f.received_s        # polled at the first step after
    after = stamped(frames, 1.5, 1.6)                                # in order: held behind the slow ones
    assert after[0].received_s == pytest.approx(1.5 - 1 / 120 + 0.2)


# ------------------------------------------------------------ dropouts, lost bodies, glitches

def test_dropout_window_leaves_exactly_those_frames_missing():
    frames = run(make(faults=[{"at_s": 0.5, "until_s": 0.6, "kind": "dropout"}]), 1.0)
    numbers = {f.frame_number for f in frames}
    expected = {n for n in range(0, 121) if not 0.5 <= n / 120 < 0.6}
    last = max(numbers)
    assert numbers == {n for n in expected if n <= last}
    assert set(range(60, 72)).isdisjoint(numbers) and {59, 72} <= numbers


def test_random_dropouts_at_the_set_rate_and_noise_unchanged_by_them():
    frames = run(make(dropout_prob=0.1), 10.0)
    missing = 1200 - len(stamped(frames, 0, 10.0))
    assert 80 < missing < 160                        # binomial(1200, 0.1): 120 +- 10.4
    clean = {f.frame_number: f for f in run(make(dropout_prob=0.0), 10.0)}
    assert all(f == clean[f.frame_number] for f in frames)


def test_lost_body_invalid_then_absent_then_back():
    faults = [{"at_s": 1.0, "until_s": 1.5, "kind": "lost_body", "body": 2},
              {"at_s": 2.0, "until_s": 2.5, "kind": "lost_body", "body": 3, "mode": "absent"},
              {"at_s": 3.0, "until_s": 3.2, "kind": "dropout", "body": 1}]
    frames = run(make(faults=faults), 4.0, poses=circles)
    assert [len(stamped(frames, a, b)) for a, b in ((1.0, 1.5), (2.0, 2.5), (3.0, 3.2))] == [60, 60, 24]
    before = stamped(frames, 0.9, 1.0)[-1].poses[2]
    for f in stamped(frames, 1.0, 1.5):
        p = f.poses[2]
        assert not p.valid and (p.x_m, p.y_m, p.yaw_rad) == (before.x_m, before.y_m, before.yaw_rad)
        assert f.poses[1].valid and f.poses[3].valid
    assert all(3 not in f.poses and f.poses[2].valid for f in stamped(frames, 2.0, 2.5))
    assert all(1 not in f.poses and set(f.poses) == {2, 3} for f in stamped(frames, 3.0, 3.2))
    assert all(set(f.poses) == set(IDS) and all(p.valid for p in f.poses.values())
               for f in stamped(frames, 0, 1.0) + stamped(frames, 1.5, 2.0) + stamped(frames, 3.2, 4.0))


def test_glitch_jumps_and_returns():
    faults = [{"at_s": 1.0, "kind": "glitch", "body": 1, "dyaw_rad": math.pi, "frames": 2},
              {"at_s": 2.0, "until_s": 2.05, "kind": "glitch", "body": "all", "dx_m": 0.5}]
    frames = run(make(noise_position_m=0, noise_yaw_rad=0, faults=faults), 3.0)
    yaw1 = [f.poses[1].yaw_rad for f in frames]
    jumped = [f for f, y in zip(frames, yaw1) if abs(wrap_angle(y - STILL[0, 2])) > 3.0]
    assert [f.frame_number for f in jumped] == [120, 121]
    assert all(f.poses[1].valid and -math.pi < f.poses[1].yaw_rad <= math.pi for f in jumped)
    assert all(f.poses[2].yaw_rad == STILL[1, 2] for f in jumped)
    shifted = [f for f in frames if f.poses[3].x_m != STILL[2, 0]]
    assert [f.frame_number for f in shifted] == [240, 241, 242, 243, 244, 245]   # [2.0, 2.05) at 120 Hz
    assert all(f.poses[k].x_m == pytest.approx(STILL[k - 1, 0] + 0.5) for f in shifted for k in IDS)


def test_undefined_body_is_neither_described_nor_streamed():
    vm = make(undefined=(3,), names={1: "boat1"})
    src = HilSource(mocap=vm)
    assert src.rigid_body_names == {1: "boat1", 2: "body2"}
    assert all(set(f.poses) == {1, 2} for f in run(vm, 0.2))


# ------------------------------------------------------------ determinism

def test_same_seed_bit_identical_other_seed_different_step_size_irrelevant():
    faults = random_faults(np.random.default_rng(3), 5.0, IDS, lost_per_min=20, glitches_per_min=30,
                           dropouts_per_min=20)
    assert faults == random_faults(np.random.default_rng(3), 5.0, IDS, lost_per_min=20, glitches_per_min=30,
                                   dropouts_per_min=20)
    kinds = {f["kind"] for f in faults}
    assert {"lost_body", "glitch", "dropout"} <= kinds
    validate_faults(faults, IDS)

    def go(seed, step_s=STEP_S, poses=circles):
        return run(make(seed, faults=faults, dropout_prob=0.02, latency_jitter_s=0.002), 5.0,
                   poses=poses, step_s=step_s)
    a, b, c = go(11), go(11), go(12)
    assert a == b
    assert a != c and [f.frame_number for f in a] != [f.frame_number for f in c]
    # the draws do not depend on the physics step (still boats: no interpolation)
    assert go(11, 0.01, lambda t: STILL) == go(11, 0.005, lambda t: STILL)[:len(go(11, 0.01, lambda t: STILL))]


# ------------------------------------------------------------ validation and misuse

BAD = [
    ({"at_s": 1, "kind": "dropot"}, r"mocap fault 1: kind: unknown 'dropot'; known: dropout, lost_body"),
    ({"kind": "dropout"}, r"mocap fault 1 \(dropout\): at_s: missing"),
    ({"at_s": -1, "kind": "dropout"}, r"at_s: must be >= 0, got -1"),
    ({"at_s": 2, "until_s": 1, "kind": "dropout"}, r"until_s: 1 must be after at_s 2"),
    ({"at_s": 1, "kind": "glitch", "body": 1, "dyaw_rad": "pi"},
     r"\(glitch\): dyaw_rad: must be a finite number, got 'pi'"),
    ({"at_s": 1, "kind": "glitch", "body": 9}, r"body: 9 is not a rigid body of the mocap \(1, 2, 3 or 'all'\)"),
    ({"at_s": 1, "kind": "glitch", "frames": 0}, r"frames: must be a whole number >= 1"),
    ({"at_s": 1, "until_s": 2, "kind": "glitch", "frames": 2}, r"frames: give frames or until_s, not both"),
    ({"at_s": 1, "kind": "rate"}, r"\(rate\): rate_hz: missing"),
    ({"at_s": 1, "kind": "rate", "rate_hz": 0}, r"rate_hz: must be > 0"),
    ({"at_s": 1, "kind": "rate", "rate_hz": 60, "body": 1}, r"\(rate\): body: applies to every body"),
    ({"at_s": 1, "kind": "lost_body", "body": 1, "mode": "gone"}, r"mode: must be 'invalid' or 'absent'"),
    ({"at_s": 1, "kind": "noise"}, r"\(noise\): position_m: give position_m and/or yaw_rad"),
    ({"at_s": 1, "kind": "latency", "latency_s": 0.1, "jitter": 1}, r"\(latency\): jitter: not a field of latency"),
    ("dropout", r"mocap fault 0: must be a mapping"),
]


@pytest.mark.parametrize("entry,message", BAD)
def test_bad_fault_entries_give_one_line_naming_entry_and_field(entry, message):
    with pytest.raises(MocapFaultError, match=message) as err:
        make(faults=[{"at_s": 0.5, "until_s": 0.6, "kind": "dropout"}, entry] if entry != "dropout" else [entry])
    text = str(err.value)
    assert "\n" not in text
    if entry != "dropout":
        assert text.startswith("mocap fault 1")


def test_harness_script_names_and_fault_objects_are_accepted():
    from hil_tests.faults import parse_faults
    script = parse_faults({"faults": [{"at_s": 1, "until_s": 2, "kind": "mocap_dropout", "body": "all"},
                                      {"at_s": 1, "until_s": 2, "kind": "mocap_noise", "body": 2, "position_m": 0.01},
                                      {"at_s": 3, "kind": "glitch", "body": 1, "dx_m": 0.2}]}, bodies=IDS)
    kinds = [(f["kind"], f["body"]) for f in validate_faults(script, IDS)]
    assert kinds == [("dropout", "all"), ("noise", 2), ("glitch", 1)]
    assert validate_faults(script, IDS)[2]["frames"] == 1


def test_misuse_fails_fast_with_one_line():
    with pytest.raises(MocapError, match=r"rng: a seeded numpy.random.Generator"):
        VirtualMocap(IDS, 7)
    with pytest.raises(MocapError, match=r"rigid_body_ids: distinct integers"):
        VirtualMocap((1, 1), np.random.default_rng(0))
    vm = make()
    with pytest.raises(MocapError, match=r"true_poses must be \(3, 3\) x_m, y_m, yaw_rad, got shape \(2, 3\)"):
        vm.advance(0.0, STILL[:2])
    vm.advance(1.0, STILL)
    with pytest.raises(MocapError, match=r"t_s 0.5 goes back from 1.0"):
        vm.advance(0.5, STILL)
    with pytest.raises(MocapBackendError, match=r"needs mocap=VirtualMocap"):
        open_mocap("hil")
    with pytest.raises(MocapBackendError, match=r"not connected"):
        HilSource(mocap=vm).poll()


def test_lockstep_poll_never_waits_on_the_wall_clock(monkeypatch):
    def forbidden(*_a, **_k):
        raise AssertionError("lockstep poll touched the wall clock")
    for name in ("sleep", "monotonic", "time", "perf_counter"):
        monkeypatch.setattr(time, name, forbidden)
    monkeypatch.setattr(select, "select", forbidden)
    vm = make(latency_s=0.05)
    src = vm.source()
    src.connect()
    assert src.poll(timeout_s=30.0) is None                 # nothing made yet: None at once
    vm.advance(0.0, STILL)
    assert src.poll(timeout_s=30.0) is None                 # frame 0 is still in flight
    vm.advance(0.05, STILL)                                   # the simulated clock moves, not the wall
    f = src.poll(timeout_s=30.0)
    assert f.frame_number == 0 and f.received_s == 0.05
    assert src.stats["frames"] == 1


# ------------------------------------------------------------ wall clock: the real NatNet client

CROSS_FAULTS = [{"at_s": 0.2, "until_s": 0.3, "kind": "dropout"},
                {"at_s": 0.1, "kind": "glitch", "body": 1, "dyaw_rad": math.pi, "frames": 2},
                {"at_s": 0.35, "until_s": 0.5, "kind": "lost_body", "body": 2},
                {"at_s": 0.4, "until_s": 0.6, "kind": "lost_body", "body": 3, "mode": "absent"},
                {"at_s": 0.55, "kind": "rate", "rate_hz": 60}]
CROSS_S = 0.8


def _cross_mocap():
    return make(21, faults=CROSS_FAULTS, dropout_prob=0.05, latency_s=0.004, names={1: "a", 2: "b", 3: "c"})


@pytest.mark.parametrize("transport", ["unicast", "multicast"])
def test_wall_clock_frames_match_lockstep_through_the_real_client(transport):
    lock = _cross_mocap()
    ref = run(lock, CROSS_S, poses=circles) + lock.take_due(math.inf)

    wall = _cross_mocap()
    with NatNetPublisher(wall, transport=transport) as pub:
        src = open_mocap("natnet", server="127.0.0.1", command_port=pub.command_port, transport=transport)
        try:
            src.connect()
            assert src.rigid_body_names == {1: "a", 2: "b", 3: "c"}
            t0 = pub.restart_clock()
            for k in range(int(round(CROSS_S / STEP_S)) + 1):
                t = k * STEP_S
                pause = t0 + t - time.monotonic()
                if pause > 0:
                    time.sleep(pause)
                wall.advance(t, circles(t))
            got = []
            while (f := src.poll(0.3)) is not None:
                got.append(f)
        finally:
            src.close()
    assert pub.frames_sent == len(ref) and src.stats["dropped"] == {}
    assert [f.frame_number for f in got] == [f.frame_number for f in ref]
    assert [f.timestamp_s for f in got] == [f.timestamp_s for f in ref]
    assert len(ref) < ref[-1].frame_number + 1                   # some frames really are missing
    for g, r in zip(got, ref):
        assert set(g.poses) == set(r.poses)
        for rb, p in r.poses.items():
            q = g.poses[rb]
            assert q.valid == p.valid
            assert abs(q.x_m - p.x_m) < 1e-6 and abs(q.y_m - p.y_m) < 1e-6      # float32 on the wire
            assert abs(wrap_angle(q.yaw_rad - p.yaw_rad)) < 2e-6
    assert any(not p.valid for f in got for p in f.poses.values())
    assert any(3 not in f.poses for f in got)


def test_vectorised_frames_equal_the_plain_float_ones(monkeypatch):
    """Many bodies are computed with numpy, a few in floats: both give the same frames."""
    import hil_tests.mocap as mocap_module
    ids = tuple(range(1, 15))
    faults = [{"at_s": 0.2, "until_s": 0.4, "kind": "noise", "body": 3, "position_m": 0.01, "yaw_rad": 0.1},
              {"at_s": 0.3, "kind": "glitch", "body": 5, "dx_m": 0.3, "dyaw_rad": math.pi, "frames": 3},
              {"at_s": 0.5, "until_s": 0.6, "kind": "glitch", "body": "all", "dy_m": -0.1},
              {"at_s": 0.1, "until_s": 0.7, "kind": "lost_body", "body": 7}]
    ph = np.linspace(0.0, 6.0, len(ids))

    def poses(t):
        return np.column_stack([2 + 0.3 * np.cos(t + ph), 1.5 + 0.3 * np.sin(t + ph), wrap_angle(t + ph + 3.0)])

    def frames(vector_min):
        monkeypatch.setattr(mocap_module, "VECTOR_MIN_BODIES", vector_min)
        vm = VirtualMocap(ids, np.random.default_rng(5), faults=faults, noise_yaw_rad=0.05)
        return run(vm, 1.0, poses=poses), vm.stats

    (vec, vec_stats), (flt, flt_stats) = frames(len(ids) - 1), frames(len(ids))
    assert len(vec) > 100 and vec_stats == flt_stats
    assert vec == flt
