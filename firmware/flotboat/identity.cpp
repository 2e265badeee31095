#include <Arduino.h>
#include <avr/eeprom.h>

#include "config.h"
#include "identity.h"
#include "fb_mavlink.h"

bool fb_identity_load(struct fb_identity *id)
{
    uint8_t rec[FB_IDENTITY_LEN];
    eeprom_read_block(rec, (const void *)FB_IDENTITY_EEPROM_ADDR, sizeof(rec));
    memset(id, 0, sizeof(*id));
    id->system_id = FB_DEFAULT_SYSTEM_ID;
    uint16_t crc = crc_calculate(rec, FB_IDENTITY_LEN - 2);
    if (rec[0] != FB_IDENTITY_MAGIC0 || rec[1] != FB_IDENTITY_MAGIC1
        || rec[2] != FB_IDENTITY_VERSION || rec[3] == 0 || rec[3] == 255
        || rec[37] != (uint8_t)crc || rec[38] != (uint8_t)(crc >> 8))
        return false;
    id->system_id = rec[3];
    id->signing = rec[4] & 1;
    memcpy(id->key, rec + 5, 32);
    id->valid = 1;
    return true;
}
