/* XBee API mode 2 (escaped) framing: RX64 (0x80) frames in, TX64 (0x00) out.
 *
 * Wire frame: 0x7E | length (u16 big-endian) | frame data | checksum, with
 * checksum = 0xFF - (sum(frame data) & 0xFF); every byte after the delimiter
 * that is 0x7E, 0x7D, 0x11 or 0x13 goes as 0x7D, byte ^ 0x20.
 * The decoder is the same state machine as onboard/flotboat/xbee.py: an
 * unescaped 0x7E always starts a new frame (a frame cut short by it is
 * dropped and counted), zero or over-long lengths and bad checksums are
 * dropped and counted, bytes outside frames are counted as junk.
 */
#pragma once
#include <stdint.h>

extern uint16_t fb_xbee_frames;    /* good frames delivered */
extern uint16_t fb_xbee_dropped;   /* bad checksum, cut short, oversize or zero length */
extern uint16_t fb_xbee_junk;      /* bytes seen outside any frame */

/* Feed one received byte; whole frames go to boat_on_xbee_frame(). */
void fb_xbee_feed(uint8_t b);

/* TX64 requests go to the 64-bit address last given to fb_xbee_set_dest
 * (the ground station's); before that fb_xbee_has_dest() is false. */
void fb_xbee_set_dest(const uint8_t dest64[8]);
bool fb_xbee_has_dest(void);
void fb_xbee_tx_begin(uint16_t payload_len);
void fb_xbee_tx_bytes(const uint8_t *p, uint16_t n);
void fb_xbee_tx_end(void);
