#include <Arduino.h>

#include "boat.h"
#include "config.h"
#include "fb_mavlink.h"
#include "mav.h"

#define MAV_HEADER_LEN FB_MAV_HEADER_LEN
#define MAV_SIG_LEN FB_MAV_SIG_LEN

mavlink_system_t mavlink_system = {FB_DEFAULT_SYSTEM_ID, FB_BOAT_COMPONENT_ID};
mavlink_status_t fb_mav_status;
uint16_t fb_mav_drops[FB_DROP_REASONS];
uint16_t fb_mav_good;

static mavlink_signing_t signing;
static bool signing_on;
static uint64_t rx_clock;   /* newest valid timestamp seen (10 us units) */

struct stream_t {
    uint8_t used, sysid, compid, link_id;
    uint8_t ts[6];   /* last accepted timestamp, little-endian 48 bit */
};
static stream_t streams[FB_SIGNING_STREAMS];

void fb_mav_init(uint8_t sysid, uint8_t compid, const uint8_t *key)
{
    mavlink_system.sysid = sysid;
    mavlink_system.compid = compid;
    memset(&fb_mav_status, 0, sizeof(fb_mav_status));
    signing_on = key != NULL;
    if (signing_on) {
        memset(&signing, 0, sizeof(signing));
        memcpy(signing.secret_key, key, sizeof(signing.secret_key));
        signing.link_id = 0;
        signing.timestamp = 1;   /* first signed frame carries 1, as the MicroPython boat */
        signing.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
        fb_mav_status.signing = &signing;
    }
}

/* true when ts (6 bytes LE) > last (6 bytes LE) */
static bool ts_greater(const uint8_t *ts, const uint8_t *last)
{
    for (int8_t i = 5; i >= 0; i--) {
        if (ts[i] != last[i])
            return ts[i] > last[i];
    }
    return false;
}

static uint64_t ts48(const uint8_t *p)
{
    uint64_t t = 0;
    for (int8_t i = 5; i >= 0; i--)
        t = (t << 8) | p[i];
    return t;
}

static void raise_clock(const uint8_t *ts)
{
    uint64_t t = ts48(ts);
    if (t > rx_clock)
        rx_clock = t;
}

/* Signature of the frame at f (sig at f + sig_at) right, and not a replay. */
static bool signature_ok(const uint8_t *f, uint8_t sig_at)
{
    const uint8_t *sig = f + sig_at;
    uint8_t want[6];
    mavlink_sha256_ctx ctx;
    mavlink_sha256_init(&ctx);
    mavlink_sha256_update(&ctx, signing.secret_key, sizeof(signing.secret_key));
    mavlink_sha256_update(&ctx, f, sig_at);
    mavlink_sha256_update(&ctx, sig, 7);   /* link id + timestamp */
    mavlink_sha256_final_48(&ctx, want);
    if (memcmp(want, sig + 7, 6) != 0)
        return false;
    uint8_t sysid = f[5], compid = f[6], link_id = sig[0];
    stream_t *free_slot = NULL;
    for (uint8_t i = 0; i < FB_SIGNING_STREAMS; i++) {
        stream_t *s = &streams[i];
        if (!s->used) {
            if (!free_slot)
                free_slot = s;
            continue;
        }
        if (s->sysid == sysid && s->compid == compid && s->link_id == link_id) {
            if (!ts_greater(sig + 1, s->ts))
                return false;   /* replay or old frame */
            memcpy(s->ts, sig + 1, 6);
            raise_clock(sig + 1);
            return true;
        }
    }
    if (ts48(sig + 1) + FB_SIGN_NEW_STREAM_WINDOW < rx_clock)
        return false;   /* a new stream more than a minute behind our clock */
    if (!free_slot)
        return false;   /* more streams than FB_SIGNING_STREAMS: refuse, never forget one */
    free_slot->used = 1;
    free_slot->sysid = sysid;
    free_slot->compid = compid;
    free_slot->link_id = link_id;
    memcpy(free_slot->ts, sig + 1, 6);
    raise_clock(sig + 1);
    return true;
}

void fb_mav_parse(const uint8_t *buf, uint8_t n)
{
    uint8_t i = 0;
    while (i < n) {
        const uint8_t *f = buf + i;
        uint8_t left = (uint8_t)(n - i);
        if (f[0] != MAVLINK_STX) {
            fb_mav_drops[FB_DROP_MAGIC]++;
            break;
        }
        if (left < MAV_HEADER_LEN + 2) {
            fb_mav_drops[FB_DROP_SHORT]++;
            break;
        }
        uint8_t plen = f[1];
        uint8_t incompat = f[2];
        uint16_t flen = MAV_HEADER_LEN + plen + 2 + ((incompat & MAVLINK_IFLAG_SIGNED) ? MAV_SIG_LEN : 0);
        if (left < flen) {
            fb_mav_drops[FB_DROP_SHORT]++;
            break;
        }
        if (incompat & ~MAVLINK_IFLAG_SIGNED) {
            fb_mav_drops[FB_DROP_INCOMPAT]++;
            break;
        }
        uint32_t msgid = f[7] | ((uint32_t)f[8] << 8) | ((uint32_t)f[9] << 16);
        const mavlink_msg_entry_t *e = mavlink_get_msg_entry(msgid);
        if (!e) {
            fb_mav_drops[FB_DROP_UNKNOWN]++;
            i = (uint8_t)(i + flen);   /* framed by the radio payload: skip it */
            continue;
        }
        uint8_t end = (uint8_t)(MAV_HEADER_LEN + plen);
        uint16_t crc = crc_calculate(f + 1, (uint16_t)(end - 1));
        crc_accumulate(e->crc_extra, &crc);
        if (f[end] != (uint8_t)(crc & 0xFF) || f[end + 1] != (uint8_t)(crc >> 8)) {
            fb_mav_drops[FB_DROP_CRC]++;
            break;
        }
        if (signing_on) {
            if (!(incompat & MAVLINK_IFLAG_SIGNED) || !signature_ok(f, (uint8_t)(end + 2))) {
                fb_mav_drops[FB_DROP_SIGNATURE]++;
                i = (uint8_t)(i + flen);
                continue;
            }
        }
        fb_mav_good++;
        boat_on_message(msgid, f[5], f[6], f[4], f + MAV_HEADER_LEN, plen);
        i = (uint8_t)(i + flen);
    }
}

/* Nothing goes out before the station was heard; the signing clock (no
 * real-time clock on board) continues from the newest valid timestamp
 * received: the next frame carries max(own, received) + 1. */
static bool may_send(void)
{
    if (!fb_xbee_has_dest())
        return false;
    if (signing_on && rx_clock >= signing.timestamp)
        signing.timestamp = rx_clock + 1;
    return true;
}

void fb_mav_send_heartbeat(const mavlink_heartbeat_t *m)
{
    if (!may_send())
        return;
    mavlink_msg_heartbeat_send_struct(MAVLINK_COMM_0, m);
}

void fb_mav_send_ack(const mavlink_command_ack_t *m)
{
    if (!may_send())
        return;
    mavlink_msg_command_ack_send_struct(MAVLINK_COMM_0, m);
}

void fb_mav_send_status(const mavlink_flotilla_boat_status_t *m)
{
    if (!may_send())
        return;
    mavlink_msg_flotilla_boat_status_send_struct(MAVLINK_COMM_0, m);
}

void fb_mav_send_switch(const mavlink_flotilla_switch_t *m)
{
    if (!may_send())
        return;
    mavlink_msg_flotilla_switch_send_struct(MAVLINK_COMM_0, m);
}
