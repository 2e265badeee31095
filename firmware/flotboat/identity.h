/* The boat's identity in EEPROM (written once per boat, see docs/firmware.md):
 *
 *   offset  size  field
 *   0       2     magic 'F' 'B'
 *   2       1     version (1)
 *   3       1     MAVLink system id (1..254)
 *   4       1     flags: bit 0 = MAVLink 2 signing on
 *   5       32    signing key (zeros when signing is off)
 *   37      2     CRC-16/MCRF4XX of bytes 0..36, little-endian
 *
 * The ground station's XBee address is not stored: the boat replies to the
 * RX64 source of the station's last valid frame (and is silent before it).
 * A missing or damaged record gives system id FB_DEFAULT_SYSTEM_ID and no
 * signing (fb_identity_load returns false, valid 0): the boat then reports
 * itself e-stopped for good (no resume), so it can never drive on another
 * boat's pose or commands.
 */
#pragma once
#include "boat.h"

#define FB_IDENTITY_LEN 39

bool fb_identity_load(struct fb_identity *id);
