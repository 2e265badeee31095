"""A virtual OptiTrack: motion-capture frames made from the physics' true poses.

Signature (what the lockstep world calls)::

    mocap = VirtualMocap(rigid_body_ids, rng, rate_hz=120.0, faults=(),
                         noise_position_m=0.0003, noise_yaw_rad=0.002,
                         latency_s=0.005, latency_jitter_s=0.0, dropout_prob=0.0,
                         names=None, undefined=(), first_frame=0)
    mocap.advance(t_s, true_poses)      # every physics step; true_poses (n, 3): x_m, y_m, yaw_rad
    src = open_mocap("hil", mocap=mocap)   # drivers.mocap.hil.HilSource: poll() never waits
    frame = src.poll(0.0)               # Frame delivered by simulated time t_s, or None

* ``rigid_body_ids``: one id per row of ``true_poses``, in the physics' boat
  order (``Hulls.eta`` rows: x, y metres, yaw radians, tank frame; yaw may be
  unwrapped). ``rng``: a seeded ``numpy.random.Generator``, the only source
  of randomness; the same seed, script and ``advance`` times give
  bit-identical frames.
* ``rate_hz``: the camera rate; frame ``n`` of a constant-rate stretch is
  stamped ``anchor_t + (n - anchor_n) / rate`` seconds (a ``rate`` fault
  re-anchors at the first frame at or after its ``at_s``).
* ``noise_position_m``, ``noise_yaw_rad``: per-axis Gaussian standard
  deviations, one number or ``{rigid_body_id: std}``. Defaults 0.3 mm and
  0.002 rad: OptiTrack in a small, well-calibrated volume tracks a rigid body
  to well under a millimetre (Motive reports a mean marker error of a few
  tenths of a mm), and a 0.25 m boat's marker spread turns that into a
  heading jitter of about 0.1 degree. Assumed figures: measure yours with
  ``flotilla mocap watch`` on a still boat.
* ``latency_s`` (+ uniform ``0..latency_jitter_s``): a frame describes the
  world at its timestamp and is delivered that much later (Motive's
  processing plus the network; 5 ms assumed). Delivery keeps frame order.
* ``dropout_prob``: each frame is lost with this probability (its frame
  number is still used: the client sees a gap, as with a lost UDP packet).
* ``faults``: a script, see :mod:`hil_tests.mocap_faults`.
* ``names``: ``{id: name}`` Motive describes (default ``body<id>``);
  ``undefined``: ids that have a boat but no rigid body in Motive: never in
  a frame nor in ``names`` (the "rigid body missing from the mocap" case).

Each frame's pose is the true pose linearly interpolated between the two
physics steps around its timestamp (yaw along the shorter arc), plus noise,
plus any glitch offset, yaw wrapped to (-pi, pi]. A body lost with mode
``invalid`` keeps the last pose it was reported at, ``valid=False``.

Randomness per frame is one fixed block of ``3 n + 2`` standard normals
(x, y, yaw noise for every body, then dropout and jitter draws), drawn
whether or not the frame is dropped, so faults never shift the noise of
other frames and the physics step size does not change the draws.

Wall-clock mode: :class:`hil_tests.mocap_natnet.NatNetPublisher` sends the
same frames as NatNet 4.1 bytes through ``drivers.natnet.server``.
"""

import math
import threading
from collections import deque

import numpy as np

from drivers.mocap.base import ColumnFrame, Frame, Pose

from .mocap_faults import active, validate_faults

DEFAULT_RATE_HZ = 120.0
DEFAULT_NOISE_POSITION_M = 0.0003
DEFAULT_NOISE_YAW_RAD = 0.002
DEFAULT_LATENCY_S = 0.005
TWO_PI = 2.0 * math.pi
VECTOR_MIN_BODIES = 12       # with more bodies than this a frame is computed with numpy, else in floats


class MocapError(ValueError):
    """Misuse of the virtual mocap (a programming error in the harness)."""


def wrap_angle(a):
    """Angles (radians, array) in (-pi, pi]; values already inside are returned unchanged."""
    a = np.asarray(a, dtype=float)
    if a.size and float(np.abs(a).max()) < math.pi:
        return a
    inside = (a > -math.pi) & (a <= math.pi)
    return np.where(inside, a, math.pi - np.mod(math.pi - a, TWO_PI))


def _wrap(a):
    """One angle (radians) in (-pi, pi]; unchanged when already inside."""
    if -math.pi < a <= math.pi:
        return a
    w = math.pi - (math.pi - a) % TWO_PI
    return w if w > -math.pi else w + TWO_PI


def _uniform(z):
    """The standard normal draw ``z`` as a uniform in [0, 1] (its CDF)."""
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


def _per_body(ids, value, what):
    if isinstance(value, dict):
        unknown = set(value) - set(ids)
        if unknown:
            raise MocapError(f"VirtualMocap {what}: {sorted(unknown, key=str)[0]!r} is not one of the rigid_body_ids")
        vals = [value.get(i, 0.0) for i in ids]
    else:
        vals = [value] * len(ids)
    out = np.array(vals, dtype=float)
    if not np.all(np.isfinite(out)) or np.any(out < 0):
        raise MocapError(f"VirtualMocap {what}: standard deviations must be finite and >= 0, got {value!r}")
    return out


class VirtualMocap:
    def __init__(self, rigid_body_ids, rng, rate_hz=DEFAULT_RATE_HZ, faults=(),
                 noise_position_m=DEFAULT_NOISE_POSITION_M, noise_yaw_rad=DEFAULT_NOISE_YAW_RAD,
                 latency_s=DEFAULT_LATENCY_S, latency_jitter_s=0.0, dropout_prob=0.0,
                 names=None, undefined=(), first_frame=0):
        ids = tuple(rigid_body_ids)
        if not ids or len(set(ids)) != len(ids) or not all(isinstance(i, int) and not isinstance(i, bool)
                                                            for i in ids):
            raise MocapError(f"VirtualMocap rigid_body_ids: distinct integers, one per boat, got {rigid_body_ids!r}")
        if not isinstance(rng, np.random.Generator):
            raise MocapError(f"VirtualMocap rng: a seeded numpy.random.Generator, got {type(rng).__name__}")
        for what, v, ok in (("rate_hz", rate_hz, lambda x: x > 0), ("latency_s", latency_s, lambda x: x >= 0),
                            ("latency_jitter_s", latency_jitter_s, lambda x: x >= 0),
                            ("dropout_prob", dropout_prob, lambda x: 0 <= x <= 1)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not ok(v):
                raise MocapError(f"VirtualMocap {what}: out of range or not a number: {v!r}")
        stray = sorted(set(undefined) - set(ids), key=str)
        if stray:
            raise MocapError(f"VirtualMocap undefined: {stray[0]!r} is not one of the rigid_body_ids")
        self.ids = ids
        self.n = len(ids)
        self.rng = rng
        self.base_rate_hz = float(rate_hz)
        self.pos_std = _per_body(ids, noise_position_m, "noise_position_m")
        self.yaw_std = _per_body(ids, noise_yaw_rad, "noise_yaw_rad")
        self._base_stds = (self.pos_std.tolist(), self.yaw_std.tolist())
        self._std_xy_yaw = np.stack([self.pos_std, self.pos_std, self.yaw_std])
        self.latency_s = float(latency_s)
        self.latency_jitter_s = float(latency_jitter_s)
        self.dropout_prob = float(dropout_prob)
        names = dict(names or {})
        self.undefined = frozenset(undefined)
        self.names = {i: names.get(i, f"body{i}") for i in ids if i not in self.undefined}
        faults = validate_faults(faults, ids)
        order = lambda f: (f["at_s"], f["index"])    # noqa: E731  (last started wins)
        self._rate_faults = sorted((f for f in faults if f["kind"] == "rate"), key=order)
        self._latency_faults = sorted((f for f in faults if f["kind"] == "latency"), key=order)
        self._noise_faults = sorted((f for f in faults if f["kind"] == "noise"), key=order)
        self._dropouts = [f for f in faults if f["kind"] == "dropout"]
        self._lost = [f for f in faults if f["kind"] == "lost_body"]
        self._glitches = [f for f in faults if f["kind"] == "glitch"]
        self._glitch_used = {f["index"]: 0 for f in self._glitches}
        self.faults = faults
        self._index = {rb: k for k, rb in enumerate(ids)}
        self.rate_hz = self._rate_at(0.0)
        self._anchor_n, self._anchor_t = int(first_frame), 0.0
        self._next_n, self._next_t = int(first_frame), 0.0
        self._prev = None                   # (t_s, (n, 3) poses) of the last advance
        self.now_s = None                   # simulated time of the last advance
        self._held = [None] * self.n       # last pose each body was reported at (x, y, yaw)
        self._last_delivery_s = -math.inf
        self._queue = deque()               # Frames in delivery order (received_s = delivery time)
        self._lock = threading.Lock()
        self.stats = {"frames": 0, "delivered": 0, "dropped": {"script": 0, "random": 0},
                      "lost_poses": 0, "glitched_poses": 0}

    # ------------------------------------------------------------ schedule

    def _last_active(self, faults, t_s, key, default):
        value = default
        for f in faults:
            if active(f, t_s):
                value = f[key]
        return value

    def _rate_at(self, t_s):
        return self._last_active(self._rate_faults, t_s, "rate_hz", self.base_rate_hz)

    def _due_frames(self, t_s):
        """(frame numbers, timestamps) of the frames stamped up to ``t_s``; moves the schedule on."""
        numbers, times = [], []
        while self._next_t <= t_s:
            n, t = self._next_n, self._next_t
            numbers.append(n)
            times.append(t)
            rate = self._rate_at(t)
            if rate != self.rate_hz:
                self._anchor_n, self._anchor_t, self.rate_hz = n, t, rate
            self._next_n = n + 1
            self._next_t = self._anchor_t + (self._next_n - self._anchor_n) / self.rate_hz
        return numbers, times

    # ------------------------------------------------------------ frames

    def advance(self, t_s, true_poses):
        """Make every frame stamped up to ``t_s`` (simulated seconds) from the true poses at ``t_s``.

        Call it at every physics step, starting at the initial state (t_s = 0).
        Returns the number of frames made (delivered ones included or not).
        """
        t_s = float(t_s)
        if not math.isfinite(t_s) or (self.now_s is not None and t_s < self.now_s):
            raise MocapError(f"VirtualMocap.advance: t_s {t_s!r} goes back from {self.now_s!r}")
        poses = np.array(true_poses, dtype=float)
        if poses.shape != (self.n, 3):
            raise MocapError(f"VirtualMocap.advance: true_poses must be ({self.n}, 3) x_m, y_m, yaw_rad, "
                             f"got shape {poses.shape}")
        if not math.isfinite(float(poses.sum())):
            raise MocapError("VirtualMocap.advance: true_poses has NaN or infinite values")
        numbers, times = self._due_frames(t_s)
        if numbers:
            self._make(numbers, times, t_s, poses)
        self._prev = (t_s, poses)
        self.now_s = t_s
        return len(numbers)

    def _make(self, numbers, times, t_s, poses):
        """The frames stamped ``times`` (interpolated truth + noise + glitches), queued one by one."""
        k, n = len(numbers), self.n
        draws = self.rng.standard_normal((k, 3 * n + 2))
        before = None
        if self._prev is not None and self._prev[0] < t_s:
            before = self._prev
        stds = [self._stds_at(t) for t in times] if self._noise_faults else None
        offsets = [self._glitch_offsets(t) for t in times] if self._glitches else None
        make_rows = self._rows_numpy if n > VECTOR_MIN_BODIES else self._rows_python
        frames = make_rows(times, t_s, poses, before, draws, stds, offsets)
        extra = draws[:, 3 * n:].tolist()
        for j in range(k):
            self._emit(numbers[j], times[j], frames[j], *extra[j])

    def _rows_python(self, times, t_s, poses, before, draws, stds, offsets):
        """(xs, ys, yaws) per frame, one value per body, in plain floats: cheaper than numpy
        for a few bodies."""
        n, now, z_all = self.n, poses.tolist(), draws.tolist()
        if before is not None:
            t0, prev = before[0], before[1].tolist()
            span = t_s - t0
            steps = [(x1 - x0, y1 - y0, _wrap(a1 - a0))       # yaw along the shorter arc
                     for (x0, y0, a0), (x1, y1, a1) in zip(prev, now)]
        pos_std, yaw_std = self._base_stds
        out = []
        for j, t in enumerate(times):
            z = z_all[j]
            if stds is not None:
                pos_std, yaw_std = stds[j]
            off = offsets[j] if offsets is not None else None
            alpha = (t - t0) / span if before is not None else 0.0
            xs, ys, yaws = [], [], []
            for i in range(n):
                if before is not None:
                    (x0, y0, a0), (dx, dy, da) = prev[i], steps[i]
                    x, y, yaw = x0 + alpha * dx, y0 + alpha * dy, a0 + alpha * da
                else:
                    x, y, yaw = now[i]
                x += pos_std[i] * z[i]
                y += pos_std[i] * z[n + i]
                yaw += yaw_std[i] * z[2 * n + i]
                if off is not None and off[i] is not None:
                    x, y, yaw = x + off[i][0], y + off[i][1], yaw + off[i][2]
                xs.append(x)
                ys.append(y)
                yaws.append(_wrap(yaw))
            out.append((xs, ys, yaws))
        return out

    def _rows_numpy(self, times, t_s, poses, before, draws, stds, offsets):
        """The same columns as ``_rows_python`` (same operations in the same order), vectorised
        in the frames' own layout: (frame, axis x/y/yaw, body)."""
        k, n = len(times), self.n
        if before is not None:
            t0, prev = before
            step = (poses - prev).T
            step[2] = wrap_angle(step[2])
            alpha = (np.array(times) - t0) / (t_s - t0)
            meas = prev.T[None] + alpha[:, None, None] * step[None]
        else:
            meas = np.broadcast_to(poses.T, (k, 3, n)).copy()
        if stds is None:
            std = self._std_xy_yaw                   # (3, n): x, y, yaw per body
        else:
            pos = np.array([s[0] for s in stds])
            std = np.stack([pos, pos, np.array([s[1] for s in stds])], axis=1)
        meas += std * draws[:, :3 * n].reshape(k, 3, n)
        for j, off in enumerate(offsets or ()):
            for i, o in enumerate(off or ()):
                if o is not None:
                    meas[j, :, i] += o
        meas[:, 2] = wrap_angle(meas[:, 2])
        return meas.tolist()

    def _stds_at(self, t_s):
        """Per-axis position and yaw standard deviations per body at frame time ``t_s``."""
        pos, yaw = list(self._base_stds[0]), list(self._base_stds[1])
        for f in self._noise_faults:
            if active(f, t_s):
                for i in (range(self.n) if f["body"] == "all" else (self._index[f["body"]],)):
                    if f["position_m"] is not None:
                        pos[i] = f["position_m"]
                    if f["yaw_rad"] is not None:
                        yaw[i] = f["yaw_rad"]
        return pos, yaw

    def _glitch_offsets(self, t_s):
        """Per body (dx_m, dy_m, dyaw_rad) or None, or None when no glitch is on."""
        off = None
        for f in self._glitches:
            if f["frames"] is not None:
                on = t_s >= f["at_s"] and self._glitch_used[f["index"]] < f["frames"]
                if on:
                    self._glitch_used[f["index"]] += 1
            else:
                on = active(f, t_s)
            if on:
                if off is None:
                    off = [None] * self.n
                for i in (range(self.n) if f["body"] == "all" else (self._index[f["body"]],)):
                    self.stats["glitched_poses"] += off[i] is None
                    dx, dy, da = off[i] or (0.0, 0.0, 0.0)
                    off[i] = (dx + f["dx_m"], dy + f["dy_m"], da + f["dyaw_rad"])
        return off

    def _lost_modes(self, t_s):
        modes = {}
        for f in self._lost:
            if active(f, t_s):
                for rb in (self.ids if f["body"] == "all" else (f["body"],)):
                    if modes.get(rb) != "absent":
                        modes[rb] = f["mode"]
        return modes

    def _poses_with_losses(self, t_s, cols):
        """The frame's poses when bodies may be lost (held pose, invalid) or absent."""
        lost = self._lost_modes(t_s) if self._lost else {}
        held = self._held
        poses = {}
        for k, (rb, x, y, yaw) in enumerate(zip(self.ids, *cols)):
            if rb in self.undefined:
                continue
            mode = lost.get(rb)
            if mode is None:
                held[k] = (x, y, yaw)
                poses[rb] = Pose(x, y, yaw, t_s, True)
                continue
            self.stats["lost_poses"] += 1
            if mode == "invalid":
                if held[k] is None:
                    held[k] = (x, y, yaw)           # lost from its first frame: Motive's first guess
                hx, hy, hyaw = held[k]
                poses[rb] = Pose(hx, hy, hyaw, t_s, False)
        return poses

    def _emit(self, number, t_s, cols, z_drop, z_jitter):
        """One frame's poses (cols: measured xs, ys, yaws, one per body) into the delivery
        queue, unless dropped.

        ``z_drop``, ``z_jitter``: standard normal draws, turned into uniforms when used."""
        self.stats["frames"] += 1
        lost = self._lost or self.undefined
        poses = self._poses_with_losses(t_s, cols) if lost else None
        if self._dropouts and any(active(f, t_s) for f in self._dropouts):
            self.stats["dropped"]["script"] += 1
            return
        if self.dropout_prob and _uniform(z_drop) < self.dropout_prob:
            self.stats["dropped"]["random"] += 1
            return
        latency = self._last_active(self._latency_faults, t_s, "latency_s", self.latency_s)
        if self.latency_jitter_s:
            latency += self.latency_jitter_s * _uniform(z_jitter)
        delivery = max(t_s + latency, self._last_delivery_s)
        self._last_delivery_s = delivery
        if poses is None:        # the common case, every body tracked: its poses made when read
            frame = ColumnFrame(number, t_s, (self.ids, *cols), delivery)
        else:
            frame = Frame(number, t_s, poses, delivery)
        with self._lock:
            self._queue.append(frame)

    # ------------------------------------------------------------ delivery

    def pop_due(self, now_s=None):
        """The oldest frame delivered by ``now_s`` (default: the last advance's t_s), or None. Never waits."""
        now_s = self.now_s if now_s is None else now_s
        if now_s is None:
            return None
        with self._lock:
            if self._queue and self._queue[0].received_s <= now_s:
                self.stats["delivered"] += 1
                return self._queue.popleft()
        return None

    def take_due(self, now_s=None):
        """Every frame delivered by ``now_s``, oldest first."""
        out = []
        while (f := self.pop_due(now_s)) is not None:
            out.append(f)
        return out

    def next_delivery_s(self):
        """Delivery time of the oldest undelivered frame, or None."""
        with self._lock:
            return self._queue[0].received_s if self._queue else None

    def source(self):
        """The lockstep MocapSource (backend ``hil``) reading this mocap."""
        from drivers.mocap import open_mocap
        return open_mocap("hil", mocap=self)
