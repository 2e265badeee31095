/* Every tunable constant of the Arduino Fio boat firmware, in one place.
 *
 * Same values and units as the MicroPython boat (onboard/flotboat/config.py)
 * and the protocol constants of drivers/mavlink/messages.py; the test
 * tests/test_firmware_build.py checks that both agree with this file.
 * Units are in the names: MS milliseconds, MM millimetres, MMPS mm/s,
 * MRADPS mrad/s, PERMILLE per mille, US microseconds.
 * Every value is a plain integer literal (the tests read this file). The
 * only numbers elsewhere are mavgen's (message ids, enums, CRC_EXTRA), the
 * SHA-256 constants (fb_sha256.cpp) and Timer1 register bits (motors.cpp).
 */
#pragma once

/* --- board ---------------------------------------------------------------- */
#define FB_F_CPU_HZ              8000000   /* Arduino Fio: ATmega328P at 8 MHz, 3.3 V */
#define FB_FLASH_LIMIT_BYTES     30720     /* 32 KiB minus the 2 KiB bootloader */
#define FB_SRAM_BYTES            2048
#define FB_MIN_STACK_BYTES       768       /* SRAM that data+bss must leave free: the
                                              stack's measured high water (553 B, signed
                                              link, tests/test_firmware_scenarios.py) + an
                                              interrupt frame + room; never below 512 */

#define FB_WATCHDOG_MS           1000      /* WDT: a hung loop resets the board (ESCs to neutral) */

/* --- identity defaults (used when the EEPROM holds no valid identity) ------ */
#define FB_DEFAULT_SYSTEM_ID     1
#define FB_IDENTITY_MAGIC0       0x46      /* 'F' */
#define FB_IDENTITY_MAGIC1       0x42      /* 'B' */
#define FB_IDENTITY_VERSION      1
#define FB_IDENTITY_EEPROM_ADDR  0
/* the e-stop latch survives resets: this EEPROM byte holds FB_ESTOP_LATCHED
 * while e-stopped (anything else: not latched; written only when it changes,
 * cleared only by the station's resume) */
#define FB_ESTOP_EEPROM_ADDR     64
#define FB_ESTOP_LATCHED         0xE5

/* --- timing (milliseconds; compared by wrap-safe unsigned subtraction) ----- */
#define FB_CONTROL_PERIOD_MS     50        /* guidance + mixing at 20 Hz */
#define FB_TELEMETRY_PERIOD_MS   1000      /* HEARTBEAT + FLOTILLA_BOAT_STATUS at 1 Hz */
#define FB_POSE_TIMEOUT_MS       1000      /* motors off after this long without an own pose */
#define FB_GCS_TIMEOUT_MS        3000      /* failsafe after this long without a GCS heartbeat
                                              (armed only once a first heartbeat was seen) */
#define FB_AGE_LIMIT_MS          65535     /* pose / heartbeat ages are held here: a long silence
                                              never wraps millis() differences back to "fresh";
                                              also pose_age_ms's cap */

/* --- guidance (laws in guidance.cpp = onboard guidance.py; docs/onboard.md) --- */
#define FB_CIRCLE_RADIUS_MM            250       /* used when a go command gives radius 0 */
#define FB_CIRCLE_SPEED_MMPS           150       /* speed along the circle at most */
#define FB_CIRCLE_SPEED_PER_SQRT_M     220       /* ... and at most this * sqrt(R) (mm/s per sqrt(m)) */
#define FB_GO_SPEED_MMPS               200       /* transit speed towards the circle */
#define FB_GO_SLOWDOWN_PER_S           250       /* transit speed: circle speed + this * |d - R| (mm/s per m) */
#define FB_CAPTURE_BAND_MM             80        /* GO -> CIRCLE once |distance - radius| < this */
#define FB_ORBIT_GAIN_PERMILLE         1500      /* vector-field gain k: course = tangent + atan(k e / R) */
#define FB_INTEGRAL_GAIN_PERMILLE      200       /* course offset += Ki * k (d - R) / R * dt (1/s) */
#define FB_INTEGRAL_LIMIT_MRAD         600       /* |course offset| of the integral at most: anti-windup */
#define FB_HEADING_GAIN_PERMILLE       1000      /* yaw-rate wanted per rad of heading error (1/s) */
#define FB_MAX_YAW_RATE_MRADPS         800       /* yaw-rate wanted at most (mrad/s) */
#define FB_RATE_GAIN_PERMILLE          1500      /* differential force per rad/s of yaw-rate error (s) */
#define FB_SPEED_GAIN_PERMILLE         8000      /* surge force per m/s of speed error (s/m) */
#define FB_TURN_SHARE_PERMILLE         800       /* governor: differential force asked above this share
                                                    of the mixer's room slows the circle */
#define FB_GOVERNOR_DOWN_PER_S         100       /* ... share of the circle speed lost per s (per mille) */
#define FB_GOVERNOR_UP_PER_S           20        /* ... and regained per s otherwise (per mille) */
#define FB_GOVERNOR_MIN_PERMILLE       200       /* ... never below this share */
#define FB_RATE_FILTER_MS              150       /* yaw-rate estimate: low-pass of differenced yaw */
#define FB_VELOCITY_FILTER_MS          300       /* velocity over ground: low-passed position, differenced, low-passed */
#define FB_POSE_GAP_RESET_MS           500       /* poses further apart restart the estimates */

/* --- thrust model and mixing ----------------------------------------------- */
/* Steady-state calibration of the hull (the nominal hull of hil_tests/hull_params.py, skeg and all):
 * both thrusters at +1000 give FULL_SPEED_MMPS, of whose drag SURGE_DRAG_LINEAR_PERMILLE
 * is linear (the rest quadratic); -1000/+1000 spins on the spot at SPIN_RATE_MRADPS,
 * YAW_DRAG_LINEAR_PERMILLE of that yaw drag linear; thrust ~ n|n|, reverse thrust taken
 * as REVERSE_THRUST_PERMILLE of forward; the ESC ignores |command| < ESC_DEAD_BAND_PERMILLE. */
#define FB_FULL_SPEED_MMPS             672
#define FB_SURGE_DRAG_LINEAR_PERMILLE  265
#define FB_SPIN_RATE_MRADPS            992
#define FB_YAW_DRAG_LINEAR_PERMILLE    851
#define FB_YAW_SKEG_DAMPING_MILLI      11650     /* + this * |u| r: the skeg's yaw damping at surge speed u
                                                    (differential force per m/s per rad/s, * 1000) */
#define FB_REVERSE_THRUST_PERMILLE     400       /* the weakest of the range (nominal 600): a turn at the
                                                    reverse limit then never pushes a hull forward */
#define FB_ESC_DEAD_BAND_PERMILLE      50        /* 20 us of the 400 us span */
#define FB_DEAD_BAND_PERMILLE          40        /* thrust commands smaller than this are sent as 0 */
#define FB_MAX_THRUST_PERMILLE         1000

/* --- PWM outputs: Timer1, phase-correct PWM, TOP = ICR1 (mode 10) ----------- */
#define FB_PWM_FREQ_HZ           50        /* RC-style bidirectional ESCs */
#define FB_PWM_NEUTRAL_US        1500
#define FB_PWM_SPAN_US           400       /* +-1000 per mille -> 1100..1900 us */
#define FB_ESC_ARM_MS            600       /* neutral only this long after boot: an RC ESC arms
                                              after 0.5 s of neutral and ignores thrust before */
#define FB_TIMER1_PRESCALER      8         /* 1 MHz timer clock: pulse = 2 * OCR1x us */
#define FB_TIMER1_TOP            10000     /* F_CPU / prescaler / (2 * PWM_FREQ_HZ) */
#define FB_LEFT_MOTOR_PIN        9         /* OC1A (PB1) */
#define FB_RIGHT_MOTOR_PIN       10        /* OC1B (PB2) */

/* --- radio ------------------------------------------------------------------ */
#define FB_UART_BAUD             57600
#define FB_UART_RX_BUFFER_BYTES  256       /* HardwareSerial buffers (the Makefile passes them to the */
#define FB_UART_TX_BUFFER_BYTES  128       /* core): a signed relay takes ~20 ms to check, ~115 B more arrive */
#define FB_XBEE_MAX_FRAME        128       /* bytes of XBee frame data buffered at most */
#define FB_SIGNING_STREAMS       4         /* (sysid, compid, link id) replay records kept */
#define FB_SIGN_NEW_STREAM_WINDOW 6000000  /* a new stream may be 1 min (10 us units) behind */

/* --- wire framing (docs/xbee.md, MAVLink 2) --------------------------------- */
#define FB_XBEE_START            0x7E      /* API frame delimiter */
#define FB_XBEE_ESC              0x7D      /* API mode 2 escape; escaped byte ^ 0x20 */
#define FB_XBEE_XON              0x11
#define FB_XBEE_XOFF             0x13
#define FB_XBEE_TX64             0x00      /* 802.15.4 TX request, 64-bit address */
#define FB_XBEE_RX64             0x80      /* 802.15.4 RX packet, 64-bit address */
#define FB_XBEE_RX64_HEADER      11        /* type, source64 (8), rssi, options */
#define FB_XBEE_TX64_HEADER      11        /* type, frame id, dest64 (8), options */
#define FB_MAV_HEADER_LEN        10        /* MAVLink 2 header including the start byte */
#define FB_MAV_SIG_LEN           13        /* link id, 48-bit timestamp, 48-bit signature */

/* --- protocol (docs/protocol.md, drivers/mavlink/messages.py) -------------- */
#define FB_GCS_SYSTEM_ID         255
#define FB_GCS_COMPONENT_ID      190
#define FB_BOAT_COMPONENT_ID     1
#define FB_POSE_SLOTS            8
#define FB_POSE_EMPTY            -32768
#define FB_YAW_SCALE             10000     /* pose relay yaw units per radian */
#define FB_COMMAND_XY_SCALE      10000     /* COMMAND_INT x/y units per metre */
#define FB_TASK_NONE             255
#define FB_COMMAND_ID_MAX        65535     /* command ids 1..65535 in COMMAND_INT z */
#define FB_CUSTOM_MODE_STATE_SHIFT    0
#define FB_CUSTOM_MODE_TASK_SHIFT     8
#define FB_CUSTOM_MODE_FAILSAFE_SHIFT 16
#define FB_HEARTBEAT_MAVLINK_VERSION  3

/* --- onboard switching (fb_switching.cpp = onboard/flotboat/switching.py;
 *     limits = drivers/mavlink/switching.py, checked by tests/test_onboard_switching_firmware.py) */
#define FB_SWITCH_MAX_TASKS          8         /* FLOTILLA_SWITCH_TASKS / FLOTILLA_COUNTS slots */
#define FB_SWITCH_MAX_EDGES          8         /* edges kept: 8 x 14 B of SRAM */
#define FB_SWITCH_EDGES_PER_MESSAGE  4         /* FLOTILLA_SWITCH_EDGES slots */
#define FB_SWITCH_COUNTS_TIMEOUT_MS  2000      /* no switching when no counts came this long */
#define FB_SWITCH_REPORT_REPEATS     2         /* a switch report is repeated with this many telemetry cycles */
#define FB_SWITCH_MAX_DELAY_MS       268435456 /* 2**28: a clock further out only schedules a redraw */
