/* The generated MAVLink C headers (mavgen, from drivers/mavlink/flotilla.xml),
 * configured for a 2 KB-SRAM AVR. Include this, never flotilla/mavlink.h.
 *
 * - one channel, its status in fb_mav_status (mav.cpp), so every file shares
 *   the sequence number and the signing state;
 * - the message-entry table (msgid -> CRC_EXTRA, lengths) lives in flash
 *   (PROGMEM): as generated it would take ~2.9 KB of SRAM;
 * - sending goes straight into an XBee TX64 frame (xbee.cpp), byte by byte,
 *   with no whole-message buffer;
 * - SHA-256 for signing is fb_sha256.cpp (fast on AVR, constants in flash).
 */
#pragma once

#include <stdint.h>
#include <string.h>
#include <avr/pgmspace.h>

#define MAVLINK_USE_CONVENIENCE_FUNCTIONS
#define MAVLINK_COMM_NUM_BUFFERS 1
#define MAVLINK_GET_CHANNEL_STATUS
#define MAVLINK_GET_MSG_ENTRY
#define MAVLINK_START_UART_SEND(chan, length) fb_xbee_tx_begin(length)
#define MAVLINK_SEND_UART_BYTES(chan, buf, length) fb_xbee_tx_bytes((const uint8_t *)(buf), length)
#define MAVLINK_END_UART_SEND(chan, length) fb_xbee_tx_end()

#include "xbee.h"
#include "fb_sha256.h"   /* before the generated headers: replaces mavlink_sha256.h */
#include "mavlink_types.h"

extern mavlink_system_t mavlink_system;
extern mavlink_status_t fb_mav_status;

static inline mavlink_status_t *mavlink_get_channel_status(uint8_t chan)
{
    (void)chan;
    return &fb_mav_status;
}

static inline const mavlink_msg_entry_t *mavlink_get_msg_entry(uint32_t msgid);

#include "flotilla/mavlink.h"

/* Entry of a message id (copied out of flash into one static slot), or NULL. */
static inline const mavlink_msg_entry_t *mavlink_get_msg_entry(uint32_t msgid)
{
    static const mavlink_msg_entry_t table[] PROGMEM = MAVLINK_MESSAGE_CRCS;
    static mavlink_msg_entry_t found;
    uint16_t lo = 0, hi = sizeof(table) / sizeof(table[0]);
    while (lo < hi) {   /* table is sorted by msgid */
        uint16_t mid = (uint16_t)((lo + hi) / 2);
        uint32_t id = pgm_read_dword(&table[mid].msgid);
        if (id == msgid) {
            memcpy_P(&found, &table[mid], sizeof(found));
            return &found;
        }
        if (id < msgid) lo = (uint16_t)(mid + 1);
        else hi = mid;
    }
    return NULL;
}
