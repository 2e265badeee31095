"""Every tunable constant of the boat, in one place (integers: mm, ms, mrad, per mille).

Identity (system id, signing key) and wiring are not here: they are per boat,
in ``boat_id.py`` written by ``flotilla onboard deploy``.  Protocol numbers
(message ids, enums, scales) are in the generated ``mavlink_table``.
"""

from micropython import const

# --- timing (milliseconds; all compared with ticks_diff) ---------------------
CONTROL_PERIOD_MS = const(50)        # guidance + mixing at 20 Hz
TELEMETRY_PERIOD_MS = const(1000)    # HEARTBEAT + FLOTILLA_BOAT_STATUS at 1 Hz
POSE_TIMEOUT_MS = const(1000)        # motors off after this long without an own pose
GCS_TIMEOUT_MS = const(3000)         # failsafe after this long without a GCS heartbeat
                                     # (armed only once a first heartbeat was seen)
AGE_LIMIT_MS = const(65535)          # pose / heartbeat ages are held here: a long silence
                                     # never wraps back to "fresh" (ticks_diff's range is
                                     # +-2**29 ms on 32-bit boards); also pose_age_ms's cap

# --- guidance (laws in guidance.py; tuned on the 3-DOF hull, docs/onboard.md) --
CIRCLE_RADIUS_MM = const(250)        # used when a go command gives radius 0
CIRCLE_SPEED_MMPS = const(150)       # speed along the circle at most
CIRCLE_SPEED_PER_SQRT_M = const(220) # ... and at most this * sqrt(R) (mm/s per sqrt(m))
GO_SPEED_MMPS = const(200)           # transit speed towards the circle
GO_SLOWDOWN_PER_S = const(250)       # transit speed: circle speed + this * |d - R| (mm/s per m)
CAPTURE_BAND_MM = const(80)          # GO -> CIRCLE once |distance - radius| < this
ORBIT_GAIN_PERMILLE = const(1500)    # vector-field gain k: course = tangent + atan(k e / R)
INTEGRAL_GAIN_PERMILLE = const(200)  # course offset += Ki * k (d - R) / R * dt (1/s)
INTEGRAL_LIMIT_MRAD = const(600)     # |course offset| of the integral at most: anti-windup
HEADING_GAIN_PERMILLE = const(1000)  # yaw-rate wanted per rad of heading error (1/s)
MAX_YAW_RATE_MRADPS = const(800)     # yaw-rate wanted at most (mrad/s)
RATE_GAIN_PERMILLE = const(1500)     # differential force per rad/s of yaw-rate error (s)
SPEED_GAIN_PERMILLE = const(8000)    # surge force per m/s of speed error (s/m)
TURN_SHARE_PERMILLE = const(800)     # governor: differential force asked above this share
                                     # of the mixer's room slows the circle
GOVERNOR_DOWN_PER_S = const(100)     # ... share of the circle speed lost per s (per mille)
GOVERNOR_UP_PER_S = const(20)        # ... and regained per s otherwise (per mille)
GOVERNOR_MIN_PERMILLE = const(200)   # ... never below this share
RATE_FILTER_MS = const(150)          # yaw-rate estimate: low-pass of differenced yaw
VELOCITY_FILTER_MS = const(300)      # velocity over ground: low-passed position, differenced, low-passed
POSE_GAP_RESET_MS = const(500)       # poses further apart restart the estimates

# --- thrust model and mixing -------------------------------------------------
# Steady-state calibration of the hull (the nominal hull of hil_tests/hull_params.py, skeg and all):
# both thrusters at +1000 give FULL_SPEED_MMPS, of whose drag SURGE_DRAG_LINEAR_PERMILLE
# is linear (the rest quadratic); -1000/+1000 spins on the spot at SPIN_RATE_MRADPS,
# YAW_DRAG_LINEAR_PERMILLE of that yaw drag linear; thrust ~ n|n|, reverse thrust taken
# as REVERSE_THRUST_PERMILLE of forward; the ESC ignores |command| < ESC_DEAD_BAND_PERMILLE.
FULL_SPEED_MMPS = const(672)
SURGE_DRAG_LINEAR_PERMILLE = const(265)
SPIN_RATE_MRADPS = const(992)
YAW_DRAG_LINEAR_PERMILLE = const(851)
YAW_SKEG_DAMPING_MILLI = const(11650) # + this * |u| r: the skeg's yaw damping at surge speed u
                                     # (differential force per m/s per rad/s, * 1000)
REVERSE_THRUST_PERMILLE = const(400)  # the weakest of the range (nominal 600): a turn at the
                                     # reverse limit then never pushes a hull forward
ESC_DEAD_BAND_PERMILLE = const(50)   # 20 us of the 400 us span
DEAD_BAND_PERMILLE = const(40)       # thrust commands smaller than this are sent as 0
MAX_THRUST_PERMILLE = const(1000)

# --- PWM outputs (hw_machine) ------------------------------------------------
PWM_FREQ_HZ = const(50)              # RC-style bidirectional ESCs
PWM_NEUTRAL_US = const(1500)
PWM_SPAN_US = const(400)             # +-1000 per mille -> 1100..1900 us
ESC_ARM_MS = const(600)              # neutral only this long after boot: an RC ESC arms after
                                     # 0.5 s of neutral and ignores thrust before

# --- main loop ---------------------------------------------------------------
LOOP_SLEEP_MS = const(2)             # pause between Boat.step() calls on a board
WATCHDOG_MS = const(1000)            # machine.WDT: a hung loop resets the board (ESCs to neutral)
BOOT_HOLD_MS = const(2000)           # main.py: after boot, a Ctrl-C this long holds the board
                                     # (no watchdog, no loop) for `flotilla onboard deploy`

# --- radio -------------------------------------------------------------------
XBEE_MAX_FRAME = const(128)          # bytes of frame data buffered at most
SIGNING_STREAMS = const(4)            # (sysid, compid, link id) replay records kept
SIGN_NEW_STREAM_WINDOW = const(6000000)  # a new signing stream may be 1 min (10 us units)
                                         # behind the boat's clock (docs/protocol.md)
COMMAND_ID_MAX = const(65535)        # command ids 1..65535 in COMMAND_INT z (docs/protocol.md)
UART_BAUD = const(57600)
UART_RXBUF_BYTES = const(512)        # machine.UART receive buffer (a signed pose relay is ~91 B on the wire)
UART_MAX_READS = const(256)          # reads per Boat.step() at most (any() may report 1 byte
                                     # at a time; 256 B per 2 ms pass >> 5.8 kB/s at 57,600 baud)
