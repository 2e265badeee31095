#include <Arduino.h>
#include <avr/eeprom.h>
#include <math.h>

#include "boat.h"
#include "config.h"
#include "fb_mavlink.h"
#include "fb_switching.h"
#include "guidance.h"
#include "mav.h"
#include "motors.h"
#include "xbee.h"

#define RX64 FB_XBEE_RX64
#define RX64_HEADER FB_XBEE_RX64_HEADER

static struct {
    uint8_t sysid;
    uint32_t last_now, uptime_ms, next_control, next_telemetry;
    bool have_pose;
    float px, py, pyaw;          /* own pose: m, m, rad */
    uint32_t pose_at, gcs_at;
    bool gcs_seen;
    uint8_t mode;                /* IDLE, GO or CIRCLE */
    bool estop;
    bool no_identity;            /* no valid EEPROM identity: e-stopped, resume denied */
    uint8_t task;
    bool have_target;
    float cx, cy, radius, speed; /* m, m, m, m/s (0: default speed) */
    int8_t direction;            /* +1 ccw, -1 cw */
    uint8_t last_seq;
    uint16_t cmd_id;             /* the last command that carried an id: its id, */
    uint16_t cmd_number;         /* MAV_CMD and result (a repeat is answered alike) */
    uint8_t cmd_result;
    uint8_t failsafe;
    int16_t thr_l, thr_r;
    struct fb_guidance guide;    /* estimates and integral of the circle controller */
    uint8_t pose_seq, guide_seq; /* own poses received / used by the guidance */
    uint32_t guide_at;           /* when the pose the guidance used last came */
    uint16_t ignored;            /* well-formed messages not for this boat */
    uint8_t rx_src[8];           /* RX64 source of the frame being parsed */
} B;

static void set_motors(int16_t l, int16_t r)
{
    B.thr_l = l;
    B.thr_r = r;
    fb_motors_set(l, r);
}

/* the e-stop latch, kept in EEPROM so that a reset (watchdog, power) comes
 * back e-stopped; eeprom_update_byte writes only a changed byte */
static void set_estop(bool on)
{
    B.estop = on;
    eeprom_update_byte((uint8_t *)FB_ESTOP_EEPROM_ADDR, on ? FB_ESTOP_LATCHED : 0);
}

static uint8_t state(void)
{
    if (B.estop)
        return FLOTILLA_BOAT_STATE_ESTOP;
    if (B.failsafe)
        return FLOTILLA_BOAT_STATE_FAILSAFE;
    return B.mode;
}

static bool due(uint32_t now, uint32_t at)
{
    return (int32_t)(now - at) >= 0;
}

void fb_boat_init(const struct fb_identity *id, uint32_t now)
{
    memset(&B, 0, sizeof(B));
    fb_guidance_reset(&B.guide);   /* not all zeros: the governor starts at full speed */
    B.sysid = id->system_id;
    fb_mav_init(id->system_id, FB_BOAT_COMPONENT_ID, id->signing ? id->key : NULL);
    B.last_now = now;
    B.next_control = now;
    B.next_telemetry = now;
    B.pose_at = now;
    B.guide_at = now;
    B.gcs_at = now;
    B.mode = FLOTILLA_BOAT_STATE_IDLE;
    B.task = FB_TASK_NONE;
    /* without its own identity the boat would take the default system id's
     * pose slot and commands (another boat's): latch it e-stopped for good */
    B.no_identity = !id->valid;
    B.estop = B.no_identity
        || eeprom_read_byte((const uint8_t *)FB_ESTOP_EEPROM_ADDR) == FB_ESTOP_LATCHED;
    fb_sw_init(id->system_id);
    set_motors(0, 0);
}

/* --- failsafes and control ------------------------------------------------------ */

static void update_failsafe(uint32_t now)
{
    uint8_t fs = 0;
    /* an age past the limit is held there, so that after 2**32 ms of
     * silence the unsigned difference cannot wrap back to a fresh one */
    if ((uint32_t)(now - B.pose_at) > FB_AGE_LIMIT_MS)
        B.pose_at = now - FB_AGE_LIMIT_MS;
    if ((uint32_t)(now - B.gcs_at) > FB_AGE_LIMIT_MS)
        B.gcs_at = now - FB_AGE_LIMIT_MS;
    if (!B.have_pose || (uint32_t)(now - B.pose_at) > FB_POSE_TIMEOUT_MS)
        fs |= FLOTILLA_FAILSAFE_POSE_LOST;
    if (B.gcs_seen && (uint32_t)(now - B.gcs_at) > FB_GCS_TIMEOUT_MS)
        fs |= FLOTILLA_FAILSAFE_GCS_LOST;
    if (B.failsafe && !fs && B.mode == FLOTILLA_BOAT_STATE_CIRCLE)
        B.mode = FLOTILLA_BOAT_STATE_GO;   /* resume the go command from scratch */
    B.failsafe = fs;
    uint8_t st = state();
    if (st == FLOTILLA_BOAT_STATE_GO || st == FLOTILLA_BOAT_STATE_CIRCLE)
        return;
    if (B.thr_l || B.thr_r)
        set_motors(0, 0);   /* at once, not at the next control tick */
}

static void control(void)
{
    uint8_t st = state();
    if ((st != FLOTILLA_BOAT_STATE_GO && st != FLOTILLA_BOAT_STATE_CIRCLE)
        || B.uptime_ms < FB_ESC_ARM_MS) {   /* the ESCs arm on neutral after power-up */
        set_motors(0, 0);
        return;
    }
    if (B.pose_seq != B.guide_seq) {   /* a new own pose since the last tick */
        fb_guidance_observe(&B.guide, B.px, B.py, B.pyaw, (int32_t)(B.pose_at - B.guide_at) / 1000.0f);
        B.guide_seq = B.pose_seq;
        B.guide_at = B.pose_at;
    }
    bool circling = st == FLOTILLA_BOAT_STATE_CIRCLE;
    int16_t l, r;
    float dist = fb_guidance_command(&B.guide, B.cx, B.cy, B.radius, B.direction, B.speed, circling,
                                     FB_CONTROL_PERIOD_MS / 1000.0f, &l, &r);
    if (!circling && fabsf(dist - B.radius) < FB_CAPTURE_BAND_MM / 1000.0f)
        B.mode = FLOTILLA_BOAT_STATE_CIRCLE;
    set_motors(l, r);
}

/* --- radio out ------------------------------------------------------------------- */

/* ref: the command id, or the frame's header seq for a command without one */
static void send_ack(uint16_t command, uint8_t result, uint16_t ref, uint8_t sysid, uint8_t compid)
{
    mavlink_command_ack_t ack;
    memset(&ack, 0, sizeof(ack));
    ack.command = command;
    ack.result = result;
    ack.result_param2 = ref;
    ack.target_system = sysid;
    ack.target_component = compid;
    fb_mav_send_ack(&ack);
}

static void send_switch_report(void)
{
    mavlink_flotilla_switch_t m;
    m.time_boot_ms = fb_sw_last.time_boot_ms;
    m.switches = fb_sw_last.switches;
    m.epoch = fb_sw_last.epoch;
    m.src = fb_sw_last.src;
    m.dst = fb_sw_last.dst;
    fb_mav_send_switch(&m);
}

/* Our own switch (onboard switching): go to task dst as a go command would, report it. */
static void switch_to(uint8_t dst, uint32_t now)
{
    float r = fb_sw_radius();
    fb_sw_task_centre(dst, &B.cx, &B.cy);
    B.task = dst;
    B.direction = r > 0.0f ? -1 : 1;
    B.radius = fabsf(r);
    B.speed = 0.0f;
    B.have_target = true;
    fb_guidance_new_task(&B.guide);
    B.mode = FLOTILLA_BOAT_STATE_GO;
    B.next_control = now;
    send_switch_report();
}

static void telemetry(uint32_t now)
{
    uint8_t st = state();
    mavlink_heartbeat_t hb;
    memset(&hb, 0, sizeof(hb));
    if (st == FLOTILLA_BOAT_STATE_ESTOP)
        hb.system_status = MAV_STATE_EMERGENCY;
    else if (st == FLOTILLA_BOAT_STATE_FAILSAFE)
        hb.system_status = MAV_STATE_CRITICAL;
    else if (st == FLOTILLA_BOAT_STATE_IDLE)
        hb.system_status = MAV_STATE_STANDBY;
    else
        hb.system_status = MAV_STATE_ACTIVE;
    hb.base_mode = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if (!B.estop)
        hb.base_mode |= MAV_MODE_FLAG_SAFETY_ARMED;
    if (st == FLOTILLA_BOAT_STATE_GO || st == FLOTILLA_BOAT_STATE_CIRCLE)
        hb.base_mode |= MAV_MODE_FLAG_GUIDED_ENABLED;
    hb.custom_mode = ((uint32_t)st << FB_CUSTOM_MODE_STATE_SHIFT)
                     | ((uint32_t)B.task << FB_CUSTOM_MODE_TASK_SHIFT)
                     | ((uint32_t)B.failsafe << FB_CUSTOM_MODE_FAILSAFE_SHIFT);
    hb.type = MAV_TYPE_SURFACE_BOAT;
    hb.autopilot = MAV_AUTOPILOT_GENERIC;
    hb.mavlink_version = FB_HEARTBEAT_MAVLINK_VERSION;
    fb_mav_send_heartbeat(&hb);

    mavlink_flotilla_boat_status_t s;
    memset(&s, 0, sizeof(s));
    s.time_boot_ms = B.uptime_ms;
    uint32_t age = FB_AGE_LIMIT_MS;
    if (B.have_pose) {
        age = now - B.pose_at;   /* held <= FB_AGE_LIMIT_MS by update_failsafe */
        if (age > FB_AGE_LIMIT_MS)
            age = FB_AGE_LIMIT_MS;
    }
    s.pose_age_ms = (uint16_t)age;
    s.rx_dropped_xbee = (uint16_t)(fb_xbee_dropped + fb_xbee_junk);
    s.rx_bad_crc = (uint16_t)(fb_mav_drops[FB_DROP_CRC] + fb_mav_drops[FB_DROP_SHORT]
                              + fb_mav_drops[FB_DROP_MAGIC] + fb_mav_drops[FB_DROP_INCOMPAT]);
    s.rx_bad_signature = fb_mav_drops[FB_DROP_SIGNATURE];
    s.thrust_left = B.thr_l;
    s.thrust_right = B.thr_r;
    s.state = st;
    s.task = B.task;
    s.last_command_seq = B.last_seq;
    s.failsafe = B.failsafe;
    fb_mav_send_status(&s);
    if (fb_sw_repeats) {   /* the last switch report again (it may have been lost) */
        fb_sw_repeats--;
        send_switch_report();
    }
}

/* --- loop ------------------------------------------------------------------------ */

void fb_boat_step(uint32_t now)
{
    B.uptime_ms += now - B.last_now;
    B.last_now = now;
    update_failsafe(now);
    uint8_t st = state();
    int16_t dst = fb_sw_poll(now, B.task, st == FLOTILLA_BOAT_STATE_GO, st == FLOTILLA_BOAT_STATE_CIRCLE,
                             B.uptime_ms);
    if (dst >= 0)
        switch_to((uint8_t)dst, now);
    if (due(now, B.next_control)) {
        control();
        uint32_t nxt = B.next_control + FB_CONTROL_PERIOD_MS;
        if (due(now, nxt))   /* fell behind: no burst of catch-up steps */
            nxt = now + FB_CONTROL_PERIOD_MS;
        B.next_control = nxt;
    }
    /* before the station is heard the boat is silent and the tick stays
     * due: the first report goes out as soon as the station is heard */
    if (due(now, B.next_telemetry) && fb_xbee_has_dest()) {
        telemetry(now);
        uint32_t nxt = B.next_telemetry + FB_TELEMETRY_PERIOD_MS;
        if (due(now, nxt))
            nxt = now + FB_TELEMETRY_PERIOD_MS;
        B.next_telemetry = nxt;
    }
}

/* --- radio in -------------------------------------------------------------------- */

void boat_on_xbee_frame(const uint8_t *data, uint8_t len)
{
    if (len < RX64_HEADER || data[0] != RX64) {
        B.ignored++;   /* TX status, modem status, AT responses... */
        return;
    }
    memcpy(B.rx_src, data + 1, 8);
    fb_mav_parse(data + RX64_HEADER, (uint8_t)(len - RX64_HEADER));
}

/* Payload of plen bytes into a zeroed struct of size n (MAVLink 2 trims zeros). */
static void unpack(void *dst, uint8_t n, const uint8_t *payload, uint8_t plen)
{
    memset(dst, 0, n);
    memcpy(dst, payload, plen < n ? plen : n);
}

static uint8_t on_command(const mavlink_command_int_t *m)
{
    uint16_t cmd = m->command;
    float p1 = m->param1;
    if (cmd == MAV_CMD_NAV_LOITER_UNLIM) {
        /* go to the task and circle it (docs/protocol.md): frame LOCAL_ENU,
         * x, y metres * 1e4 (tank frame), param1 task index, param2 speed
         * m/s (0 default), param3 radius m, positive clockwise from above. */
        float radius = m->param3;
        if (B.estop || m->frame != MAV_FRAME_LOCAL_ENU || !(fabsf(radius) > 0.0f && isfinite(radius)))
            return MAV_RESULT_DENIED;   /* e-stopped, wrong frame, radius 0, NaN or infinite */
        int8_t direction = radius > 0.0f ? -1 : 1;
        radius = fabsf(radius);
        float speed = m->param2;
        if (!(speed > 0.0f))
            speed = 0.0f;
        else if (speed > FB_FULL_SPEED_MMPS / 1000.0f)
            speed = FB_FULL_SPEED_MMPS / 1000.0f;
        B.task = (p1 == p1 && p1 >= 0.0f && p1 < (float)FB_TASK_NONE) ? (uint8_t)p1 : FB_TASK_NONE;
        B.cx = m->x / (float)FB_COMMAND_XY_SCALE;
        B.cy = m->y / (float)FB_COMMAND_XY_SCALE;
        B.radius = radius;
        B.direction = direction;
        B.speed = speed;
        B.have_target = true;
        fb_guidance_new_task(&B.guide);
        B.mode = FLOTILLA_BOAT_STATE_GO;
        B.next_control = millis();   /* act at once */
        return MAV_RESULT_ACCEPTED;
    }
    if (cmd == MAV_CMD_COMPONENT_ARM_DISARM && p1 == 1.0f) {
        if (B.no_identity)
            return MAV_RESULT_DENIED;        /* write the EEPROM identity first */
        if (B.estop) {                       /* resume: clears the latch, boat idles */
            set_estop(false);
            B.mode = FLOTILLA_BOAT_STATE_IDLE;
        }
        return MAV_RESULT_ACCEPTED;          /* not e-stopped: no change */
    }
    if (cmd == MAV_CMD_DO_FLIGHTTERMINATION || cmd == MAV_CMD_COMPONENT_ARM_DISARM) {
        if (cmd == MAV_CMD_DO_FLIGHTTERMINATION && !(p1 > 0.5f))
            return MAV_RESULT_FAILED;        /* "terminate: no" changes nothing */
        set_estop(true);                     /* e-stop (or disarm), latched */
        B.mode = FLOTILLA_BOAT_STATE_IDLE;
        set_motors(0, 0);
        return MAV_RESULT_ACCEPTED;
    }
    if (cmd == MAV_CMD_DO_PAUSE_CONTINUE) {
        if (B.estop)
            return MAV_RESULT_DENIED;
        if (p1 == 0.0f) {                    /* hold: motors off, task kept, not latched */
            B.mode = FLOTILLA_BOAT_STATE_IDLE;
            set_motors(0, 0);
            return MAV_RESULT_ACCEPTED;
        }
        if (p1 != 1.0f || !B.have_target)
            return MAV_RESULT_DENIED;        /* not "continue" (0.5, NaN...), or no task kept */
        B.mode = FLOTILLA_BOAT_STATE_GO;     /* continue the last go command */
        B.next_control = millis();
        return MAV_RESULT_ACCEPTED;
    }
    return MAV_RESULT_UNSUPPORTED;
}

void boat_on_message(uint32_t msgid, uint8_t sysid, uint8_t compid, uint8_t seq,
                     const uint8_t *payload, uint8_t plen)
{
    if (sysid != FB_GCS_SYSTEM_ID) {
        B.ignored++;   /* only the ground station is obeyed */
        return;
    }
    fb_xbee_set_dest(B.rx_src);
    uint32_t now = millis();
    if (msgid == MAVLINK_MSG_ID_FLOTILLA_POSE_RELAY) {
        mavlink_flotilla_pose_relay_t m;
        unpack(&m, sizeof(m), payload, plen);
        int16_t slot = (int16_t)B.sysid - m.sysid_base;
        if (slot >= 0 && slot < FB_POSE_SLOTS && m.x[slot] != FB_POSE_EMPTY) {
            B.px = m.x[slot] / 1000.0f;
            B.py = m.y[slot] / 1000.0f;
            B.pyaw = m.yaw[slot] / (float)FB_YAW_SCALE;
            B.have_pose = true;
            B.pose_at = now;
            B.pose_seq++;
        }
        return;
    }
    if (msgid == MAVLINK_MSG_ID_HEARTBEAT) {
        mavlink_heartbeat_t m;
        unpack(&m, sizeof(m), payload, plen);
        if (m.type == MAV_TYPE_GCS) {
            B.gcs_at = now;
            B.gcs_seen = true;
        }
        return;
    }
    if (msgid == MAVLINK_MSG_ID_FLOTILLA_COUNTS) {
        mavlink_flotilla_counts_t m;
        unpack(&m, sizeof(m), payload, plen);
        fb_sw_on_counts(m.config, m.epoch, m.x, m.flags, now);
        return;
    }
    if (msgid == MAVLINK_MSG_ID_FLOTILLA_SWITCH_TASKS) {
        mavlink_flotilla_switch_tasks_t m;
        unpack(&m, sizeof(m), payload, plen);
        fb_sw_on_tasks(m.config, m.n_tasks, m.n_edges, m.seed, m.radius, m.x, m.y);
        return;
    }
    if (msgid == MAVLINK_MSG_ID_FLOTILLA_SWITCH_EDGES) {
        mavlink_flotilla_switch_edges_t m;
        unpack(&m, sizeof(m), payload, plen);
        fb_sw_on_edges(m.config, m.n_edges, m.edge_base, m.i, m.j, m.k_fwd, m.k_rev, m.beta);
        return;
    }
    if (msgid == MAVLINK_MSG_ID_COMMAND_INT) {
        mavlink_command_int_t m;
        unpack(&m, sizeof(m), payload, plen);
        if (m.target_system != B.sysid && m.target_system != 0) {
            B.ignored++;
            return;
        }
        /* the command id, 1..FB_COMMAND_ID_MAX; anything else (0, NaN, 0.5): none */
        float z = m.z;
        uint16_t cid = (z >= 1.0f && z <= (float)FB_COMMAND_ID_MAX && z == (float)(uint16_t)z)
                       ? (uint16_t)z : 0;
        uint8_t result;
        if (cid && cid == B.cmd_id && m.command == B.cmd_number) {
            if (m.target_system == 0)
                return;                   /* a repeated broadcast: acted on and answered once */
            result = B.cmd_result;        /* a retry: the first answer again, no action */
        } else {
            result = on_command(&m);
            if (cid) {
                B.cmd_id = cid;
                B.cmd_number = m.command;
                B.cmd_result = result;
            }
            if (result == MAV_RESULT_ACCEPTED)
                B.last_seq = cid ? (uint8_t)cid : seq;
        }
        send_ack(m.command, result, cid ? cid : seq, sysid, compid);
        update_failsafe(now);
        return;
    }
    B.ignored++;
}
