/* The boat's identity in EEPROM (written once per boat, see docs/firmware.md):
 *
 *   offset  size  field
 *   0       2     magic 'F' 'B'
 *   2       1     version (1)
 *   3       1     MAVLink system id (1..254)
 *   4       8     ground station's XBee 64-bit address, big-endian
 *   12      1     flags: bit 0 = MAVLink 2 signing on
 *   13      32    signing key (zeros when signing is off)
 *   45      2     CRC-16/MCRF4XX of bytes 0..44, little-endian
 *
 * A missing or damaged record gives system id FB_DEFAULT_SYSTEM_ID, the
 * broadcast address and no signing (fb_identity_load returns false).
 */
#pragma once
#include "boat.h"

#define FB_IDENTITY_LEN 47

bool fb_identity_load(struct fb_identity *id);
