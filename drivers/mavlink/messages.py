"""Flotilla's use of MAVLink: who sends what, with which units and meaning.

The authoritative prose is ``docs/protocol.md``; this module is its code.
Every message is built from the generated dialect (``drivers.mavlink.dialect()``).

Identities: the ground station is system 255, component 190
(MAV_COMP_ID_MISSIONPLANNER); a boat is its mission ``system_id`` (1..254),
component 1 (MAV_COMP_ID_AUTOPILOT1).

Commands travel as COMMAND_INT (never COMMAND_LONG) so boats parse one
message type. A command's identity is its *command id* (1..65535, in the
COMMAND_INT's ``z`` field, which no Flotilla command uses otherwise): a retry
is a new frame (new header seq, new signature timestamp) carrying the same id,
and a boat acts on an id once and answers a repeat with the first result.
The boat echoes the id in COMMAND_ACK.result_param2 and its low 8 bits in
FLOTILLA_BOAT_STATUS.last_command_seq. A command without an id (``z`` 0, the
builders' default) is acted on every time and echoed by its header ``seq``.
"""

import math

from . import dialect

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190      # MAV_COMP_ID_MISSIONPLANNER
BOAT_COMPONENT_ID = 1       # MAV_COMP_ID_AUTOPILOT1

POSE_SLOTS = 8              # boats per FLOTILLA_POSE_RELAY (array length in flotilla.xml)
POSE_EMPTY = -32768         # INT16_MIN in x: slot empty
POSITION_LIMIT_MM = 32767
YAW_SCALE = 1e4             # pose relay yaw units per radian (1e-4 rad)
COMMAND_XY_SCALE = 1e4      # COMMAND_INT x/y units per metre (MAVLink: local "meters * 1e4")
TASK_NONE = 255
COMMAND_ID_NONE = 0         # z = 0: a command without an id (acted on every time)
COMMAND_ID_MAX = 65535      # command ids are 1..65535, carried in COMMAND_INT.z (exact in float32)

# custom_mode layout in a boat's HEARTBEAT
CUSTOM_MODE_STATE_SHIFT = 0     # bits 0..7: FLOTILLA_BOAT_STATE
CUSTOM_MODE_TASK_SHIFT = 8      # bits 8..15: task index (255 none)
CUSTOM_MODE_FAILSAFE_SHIFT = 16  # bits 16..23: FLOTILLA_FAILSAFE bitmask


class ProtocolError(ValueError):
    """A value that cannot be put on the wire (out of range, wrong kind)."""


def _d():
    return dialect()


# ---------------------------------------------------------------- pose relay

def _mm(name, metres):
    if not math.isfinite(float(metres)):
        raise ProtocolError(f"{name}: {metres} m is not finite (leave an untracked boat out)")
    v = int(round(float(metres) * 1000.0))
    if not -POSITION_LIMIT_MM <= v <= POSITION_LIMIT_MM:
        raise ProtocolError(f"{name}: {metres} m is outside the pose relay range +-32.767 m")
    return v


def yaw_to_wire(yaw_rad):
    """Yaw (radians, any finite value) -> int16 in 1e-4 rad, wrapped to [-pi, pi]."""
    if not math.isfinite(float(yaw_rad)):
        raise ProtocolError(f"yaw: {yaw_rad} rad is not finite (leave an untracked boat out)")
    wrapped = math.atan2(math.sin(yaw_rad), math.cos(yaw_rad))
    return int(round(wrapped * YAW_SCALE))


def pose_windows(system_ids):
    """Group system ids into relay messages: ``[(sysid_base, [ids]), ...]``.

    Greedy from the smallest id: each message covers ids base..base+7. This
    is the fewest messages for any set of ids; 8 consecutive ids share one.
    """
    ids = sorted(set(int(s) for s in system_ids))
    for s in ids:
        if not 1 <= s <= 254:
            raise ProtocolError(f"system_id: {s} is not a boat system id (1..254)")
    windows = []
    for s in ids:
        if windows and s < windows[-1][0] + POSE_SLOTS:
            windows[-1][1].append(s)
        else:
            windows.append((s, [s]))
    return windows


def _relay_slots(poses):
    """``[(sysid_base, x, y, yaw), ...]``: each relay message's slots, on the wire's scales."""
    out = []
    for base, ids in pose_windows(poses):
        x = [POSE_EMPTY] * POSE_SLOTS
        y = [0] * POSE_SLOTS
        yaw = [0] * POSE_SLOTS
        for s in ids:
            px, py, pyaw = poses[s]
            i = s - base
            x[i] = _mm(f"boat {s} x", px)
            y[i] = _mm(f"boat {s} y", py)
            yaw[i] = yaw_to_wire(pyaw)
        out.append((base, x, y, yaw))
    return out


def pose_relay_messages(poses, frame):
    """FLOTILLA_POSE_RELAY messages for one motion-capture frame.

    ``poses``: ``{system_id: (x_m, y_m, yaw_rad)}`` of the tracked boats
    (tank frame, metres, radians). ``frame``: the mocap frame number (sent
    modulo 65536). Untracked boats are simply left out (their slot is empty).
    """
    relay = _d().MAVLink_flotilla_pose_relay_message
    return [relay(x, y, yaw, int(frame) & 0xFFFF, base) for base, x, y, yaw in _relay_slots(poses)]


def pose_relay_payloads(poses, frame):
    """The same relay as :func:`pose_relay_messages`, as ``(message class, payload bytes)``
    per message, packed in the dialect's field order without building message objects
    (the hot path of the daemon's relay: :meth:`MavlinkEndpoint.encode_payload`)."""
    relay = _d().MAVLink_flotilla_pose_relay_message
    pack, f = relay.unpacker.pack, int(frame) & 0xFFFF
    return [(relay, pack(*x, *y, *yaw, f, base)) for base, x, y, yaw in _relay_slots(poses)]


def pose_relay_entries(msg):
    """``[(system_id, x_m, y_m, yaw_rad), ...]`` of the filled slots of a relay."""
    out = []
    for i in range(POSE_SLOTS):
        if msg.x[i] == POSE_EMPTY:
            continue
        out.append((msg.sysid_base + i, msg.x[i] / 1000.0, msg.y[i] / 1000.0, msg.yaw[i] / YAW_SCALE))
    return out


# ---------------------------------------------------------------- commands

def _check_command_id(command_id):
    if isinstance(command_id, bool) or not isinstance(command_id, int) \
            or not COMMAND_ID_NONE <= command_id <= COMMAND_ID_MAX:
        raise ProtocolError(f"command_id: {command_id!r} not an integer in 0..{COMMAND_ID_MAX} (0: none)")
    return command_id


def _command(target_system, command, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, command_id=0):
    d = _d()
    return d.MAVLink_command_int_message(
        target_system, BOAT_COMPONENT_ID if target_system else 0,
        d.MAV_FRAME_LOCAL_ENU, command, 0, 0, p1, p2, p3, p4, x, y,
        float(_check_command_id(command_id)))


def command_id_of(msg):
    """The command id a COMMAND_INT carries (0: none), read the way a boat reads it."""
    z = msg.z
    if 1.0 <= z <= COMMAND_ID_MAX and z == int(z):
        return int(z)
    return COMMAND_ID_NONE


def next_command_id(command_id):
    """The id after ``command_id``: 1..65535, wrapping to 1 (0 means "no id")."""
    return command_id % COMMAND_ID_MAX + 1


def go_command(target_system, task_index, x_m, y_m, radius_m, clockwise=False, speed_m_s=0.0,
               command_id=0):
    """Go to a task and circle it: COMMAND_INT MAV_CMD_NAV_LOITER_UNLIM.

    frame MAV_FRAME_LOCAL_ENU (tank frame, z up); x, y = metres * 1e4;
    param1 = task index; param2 = speed m/s (0: the boat's default);
    param3 = radius m, positive clockwise seen from above, negative
    counter-clockwise (MAVLink's sign rule); param4 = NaN (no yaw wish);
    z = the command id (1..65535; 0: none, see the module docstring).
    Meaning in Flotilla: travel to the circle, then circle it until the
    next command (not ArduPilot Rover's hold-within-radius).
    """
    if not 0 <= int(task_index) < TASK_NONE:
        raise ProtocolError(f"task_index: {task_index} not in 0..254")
    if not (radius_m > 0 and math.isfinite(radius_m)):
        raise ProtocolError(f"radius_m: {radius_m} must be finite and > 0 (boats deny others)")
    for name, v in (("x_m", x_m), ("y_m", y_m)):
        if not math.isfinite(v) or abs(v * COMMAND_XY_SCALE) > 2**31 - 1:
            raise ProtocolError(f"{name}: {v} m is not a finite local position within +-214 km")
    if not (math.isfinite(speed_m_s) and speed_m_s >= 0):
        raise ProtocolError(f"speed_m_s: {speed_m_s} must be finite and >= 0 (0: the boat's default)")
    xs, ys = int(round(x_m * COMMAND_XY_SCALE)), int(round(y_m * COMMAND_XY_SCALE))
    r = float(radius_m) if clockwise else -float(radius_m)
    return _command(target_system, _d().MAV_CMD_NAV_LOITER_UNLIM,
                    float(task_index), float(speed_m_s), r, math.nan, xs, ys, command_id)


def estop_command(target_system=0, command_id=0):
    """E-stop (latched, motors off): MAV_CMD_DO_FLIGHTTERMINATION param1=1.

    ``target_system`` 0 addresses every boat.
    """
    return _command(target_system, _d().MAV_CMD_DO_FLIGHTTERMINATION, 1.0, command_id=command_id)


def resume_command(target_system=0, command_id=0):
    """Clear a latched e-stop: MAV_CMD_COMPONENT_ARM_DISARM param1=1 (boat -> IDLE).

    (MAV_CMD_COMPONENT_ARM_DISARM param1=0 is an e-stop too.)
    """
    return _command(target_system, _d().MAV_CMD_COMPONENT_ARM_DISARM, 1.0, command_id=command_id)


def hold_command(target_system=0, command_id=0):
    """Hold (motors off, not latched): MAV_CMD_DO_PAUSE_CONTINUE param1=0."""
    return _command(target_system, _d().MAV_CMD_DO_PAUSE_CONTINUE, 0.0, command_id=command_id)


def continue_command(target_system=0, command_id=0):
    """Resume the last go command after a hold: MAV_CMD_DO_PAUSE_CONTINUE param1=1."""
    return _command(target_system, _d().MAV_CMD_DO_PAUSE_CONTINUE, 1.0, command_id=command_id)


def command_ack(command, result, command_ref, gcs_system=GCS_SYSTEM_ID, gcs_component=GCS_COMPONENT_ID):
    """A boat's COMMAND_ACK: result_param2 carries the command's id (its header seq if it had none)."""
    return _d().MAVLink_command_ack_message(command, result, 0, int(command_ref), gcs_system, gcs_component)


# ---------------------------------------------------------------- heartbeats and status

_SYSTEM_STATUS = {  # FLOTILLA_BOAT_STATE -> MAV_STATE
    0: "MAV_STATE_STANDBY", 1: "MAV_STATE_ACTIVE", 2: "MAV_STATE_ACTIVE",
    3: "MAV_STATE_CRITICAL", 4: "MAV_STATE_EMERGENCY",
}


def gcs_heartbeat():
    d = _d()
    return d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3)


def boat_custom_mode(state, task=TASK_NONE, failsafe=0):
    return ((int(state) & 0xFF) << CUSTOM_MODE_STATE_SHIFT | (int(task) & 0xFF) << CUSTOM_MODE_TASK_SHIFT
            | (int(failsafe) & 0xFF) << CUSTOM_MODE_FAILSAFE_SHIFT)


def decode_custom_mode(custom_mode):
    """``(state, task, failsafe)`` from a boat HEARTBEAT's custom_mode."""
    return (custom_mode >> CUSTOM_MODE_STATE_SHIFT) & 0xFF, (custom_mode >> CUSTOM_MODE_TASK_SHIFT) & 0xFF, \
        (custom_mode >> CUSTOM_MODE_FAILSAFE_SHIFT) & 0xFF


def boat_heartbeat(state, task=TASK_NONE, failsafe=0):
    d = _d()
    base = d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if state != d.FLOTILLA_BOAT_STATE_ESTOP:
        base |= d.MAV_MODE_FLAG_SAFETY_ARMED
    if state in (d.FLOTILLA_BOAT_STATE_GO, d.FLOTILLA_BOAT_STATE_CIRCLE):
        base |= d.MAV_MODE_FLAG_GUIDED_ENABLED
    status = getattr(d, _SYSTEM_STATUS[int(state)])
    return d.MAVLink_heartbeat_message(d.MAV_TYPE_SURFACE_BOAT, d.MAV_AUTOPILOT_GENERIC, base,
                                       boat_custom_mode(state, task, failsafe), status, 3)


def boat_status(time_boot_ms, state, task=TASK_NONE, last_command_seq=0, failsafe=0, pose_age_ms=0,
                rx_dropped_xbee=0, rx_bad_crc=0, rx_bad_signature=0, thrust_left=0, thrust_right=0):
    return _d().MAVLink_flotilla_boat_status_message(
        int(time_boot_ms) & 0xFFFFFFFF, min(int(pose_age_ms), 0xFFFF), rx_dropped_xbee & 0xFFFF,
        rx_bad_crc & 0xFFFF, rx_bad_signature & 0xFFFF, thrust_left, thrust_right, state, task,
        last_command_seq & 0xFF, failsafe)
