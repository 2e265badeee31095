/* The boat: radio in, state machine, guidance, motors and telemetry out.
 * Same behaviour as onboard/flotboat/boat.py (see docs/firmware.md).
 * States (FLOTILLA_BOAT_STATE, docs/protocol.md): IDLE, GO, CIRCLE, FAILSAFE
 * (motors off while the own pose or the GCS heartbeat is missing; when both
 * are back the boat resumes its go command in GO, or idles if it had none),
 * ESTOP (latched until an explicit resume). Only frames from the ground
 * station (system 255) are obeyed; replies go to the XBee address it last
 * sent from, and nothing is sent before it was heard.
 *
 * fb_boat_step(now) does one pass after the sketch drained the UART into
 * fb_xbee_feed(): check the failsafes, run guidance every
 * FB_CONTROL_PERIOD_MS and send telemetry every FB_TELEMETRY_PERIOD_MS.
 * Times are millis() values; ages are unsigned differences (wrap-safe), due
 * times compare by the sign of the 32-bit difference.
 */
#pragma once
#include <stdint.h>

struct fb_identity {
    uint8_t system_id;
    uint8_t signing;       /* 1: sign and check MAVLink 2 frames with key */
    uint8_t key[32];
    uint8_t valid;         /* 0: no valid EEPROM record (system_id is the default) */
};

void fb_boat_init(const struct fb_identity *id, uint32_t now);
void fb_boat_step(uint32_t now);

/* called by xbee.cpp / mav.cpp */
void boat_on_xbee_frame(const uint8_t *data, uint8_t len);
void boat_on_message(uint32_t msgid, uint8_t sysid, uint8_t compid, uint8_t seq,
                     const uint8_t *payload, uint8_t plen);
