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

# --- guidance ----------------------------------------------------------------
CIRCLE_RADIUS_MM = const(250)        # used when a go command gives radius 0
CIRCLE_SPEED_MMPS = const(150)       # speed along the circle
GO_SPEED_MMPS = const(250)           # transit speed towards the circle
CAPTURE_BAND_MM = const(80)          # GO -> CIRCLE once |distance - radius| < this
ORBIT_GAIN_PERMILLE = const(2500)    # vector-field gain k: course = tangent + atan(k (d - R) / R)
HEADING_GAIN_PERMILLE = const(3000)  # yaw-rate command per rad of course error (1/s)
MAX_YAW_RATE_MRADPS = const(1500)    # yaw-rate command limit (mrad/s)

# --- thrust model and mixing -------------------------------------------------
# Calibration of the hull: full forward thrust on both sides gives
# FULL_SPEED_MMPS; full differential thrust (one +1, one -1) gives
# FULL_YAW_RATE_MRADPS.
FULL_SPEED_MMPS = const(400)
FULL_YAW_RATE_MRADPS = const(2000)
DEAD_BAND_PERMILLE = const(40)       # thrust commands smaller than this are sent as 0
MAX_THRUST_PERMILLE = const(1000)

# --- PWM outputs (hw_machine) ------------------------------------------------
PWM_FREQ_HZ = const(50)              # RC-style bidirectional ESCs
PWM_NEUTRAL_US = const(1500)
PWM_SPAN_US = const(400)             # +-1000 per mille -> 1100..1900 us

# --- main loop ---------------------------------------------------------------
LOOP_SLEEP_MS = const(2)             # pause between Boat.step() calls on a board
WATCHDOG_MS = const(1000)            # machine.WDT: a hung loop resets the board (ESCs to neutral)

# --- radio -------------------------------------------------------------------
XBEE_MAX_FRAME = const(128)          # bytes of frame data buffered at most
SIGN_NEW_STREAM_WINDOW = const(6000000)  # a new signing stream may be 1 min (10 us units)
                                         # behind the boat's clock (docs/protocol.md)
UART_BAUD = const(57600)
UART_RXBUF_BYTES = const(512)        # machine.UART receive buffer (a signed pose relay is ~91 B on the wire)
UART_MAX_READS = const(256)          # reads per Boat.step() at most (any() may report 1 byte
                                     # at a time; 256 B per 2 ms pass >> 5.8 kB/s at 57,600 baud)
