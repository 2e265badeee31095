/* MAVLink 2 receive path for one radio payload, and the shared link state.
 *
 * fb_mav_parse(buf, n) splits one RX64 payload into whole MAVLink 2 frames
 * and checks each one exactly as onboard/flotboat/mavlink.py does: a frame
 * that cannot be trusted is dropped and counted (fb_mav_drops[reason]) and,
 * for a bad start byte, short frame, unknown incompatibility flag or bad
 * CRC, parsing of that payload stops (its length cannot be trusted). CRC_EXTRA
 * comes from the generated message-entry table (in flash). A message id that
 * is not in the table is skipped by its length. With a signing key, frames
 * unsigned, badly signed or replayed (timestamp not above the last one of
 * their (sysid, compid, link id) stream, or a new stream more than a minute
 * behind the newest valid timestamp seen) are dropped as DROP_SIGNATURE.
 * Accepted frames go to boat_on_message().
 */
#pragma once
#include <stdint.h>

enum {
    FB_DROP_SHORT = 0,     /* truncated / shorter than its length field says */
    FB_DROP_MAGIC = 1,     /* not a MAVLink 2 start byte */
    FB_DROP_CRC = 2,       /* checksum mismatch */
    FB_DROP_UNKNOWN = 3,   /* message id not in the table */
    FB_DROP_INCOMPAT = 4,  /* unknown incompatibility flags */
    FB_DROP_SIGNATURE = 5, /* unsigned when a key is set, bad signature or replay */
    FB_DROP_REASONS = 6
};

extern uint16_t fb_mav_drops[FB_DROP_REASONS];
extern uint16_t fb_mav_good;

/* sysid/compid of our frames; key: 32 bytes to sign and check, or NULL. */
void fb_mav_init(uint8_t sysid, uint8_t compid, const uint8_t *key);
void fb_mav_parse(const uint8_t *buf, uint8_t n);

/* Send one message as a TX64 frame to the ground station (signed when a key
 * is set). */
struct __mavlink_heartbeat_t;
struct __mavlink_command_ack_t;
struct __mavlink_flotilla_boat_status_t;
struct __mavlink_flotilla_switch_t;
void fb_mav_send_heartbeat(const struct __mavlink_heartbeat_t *m);
void fb_mav_send_ack(const struct __mavlink_command_ack_t *m);
void fb_mav_send_status(const struct __mavlink_flotilla_boat_status_t *m);
void fb_mav_send_switch(const struct __mavlink_flotilla_switch_t *m);
