#include <Arduino.h>

#include "boat.h"
#include "config.h"
#include "xbee.h"

#define XB_START FB_XBEE_START
#define XB_ESC   FB_XBEE_ESC
#define XB_XON   FB_XBEE_XON
#define XB_XOFF  FB_XBEE_XOFF
#define XB_TX64  FB_XBEE_TX64

enum { S_WAIT, S_LEN_HI, S_LEN_LO, S_DATA, S_CSUM };

uint16_t fb_xbee_frames;
uint16_t fb_xbee_dropped;
uint16_t fb_xbee_junk;

static uint8_t rx_buf[FB_XBEE_MAX_FRAME];
static uint8_t rx_state = S_WAIT;
static bool rx_esc;
static uint16_t rx_need;
static uint8_t rx_n;
static uint8_t rx_sum;

void fb_xbee_feed(uint8_t b)
{
    if (b == XB_START) {
        if (rx_state != S_WAIT)
            fb_xbee_dropped++;   /* cut short by a new delimiter */
        rx_state = S_LEN_HI;
        rx_esc = false;
        return;
    }
    if (rx_state == S_WAIT) {
        fb_xbee_junk++;
        return;
    }
    if (rx_esc) {
        b ^= 0x20;
        rx_esc = false;
    } else if (b == XB_ESC) {
        rx_esc = true;
        return;
    }
    switch (rx_state) {
    case S_LEN_HI:
        rx_need = (uint16_t)b << 8;
        rx_state = S_LEN_LO;
        break;
    case S_LEN_LO:
        rx_need |= b;
        if (rx_need == 0 || rx_need > FB_XBEE_MAX_FRAME) {
            fb_xbee_dropped++;
            rx_state = S_WAIT;
        } else {
            rx_n = 0;
            rx_sum = 0;
            rx_state = S_DATA;
        }
        break;
    case S_DATA:
        rx_buf[rx_n++] = b;
        rx_sum += b;
        if (rx_n == rx_need)
            rx_state = S_CSUM;
        break;
    default: /* S_CSUM */
        rx_state = S_WAIT;
        if ((uint8_t)(rx_sum + b) == 0xFF) {
            fb_xbee_frames++;
            boat_on_xbee_frame(rx_buf, rx_n);
        } else {
            fb_xbee_dropped++;
        }
        break;
    }
}

/* --- transmit --------------------------------------------------------------- */

static uint8_t tx_dest[8];
static bool tx_has_dest;
static uint8_t tx_sum;

static void put_escaped(uint8_t b)
{
    if (b == XB_START || b == XB_ESC || b == XB_XON || b == XB_XOFF) {
        Serial.write((uint8_t)XB_ESC);
        Serial.write((uint8_t)(b ^ 0x20));
    } else {
        Serial.write(b);
    }
}

static void put_data(uint8_t b)
{
    tx_sum += b;
    put_escaped(b);
}

void fb_xbee_set_dest(const uint8_t dest64[8])
{
    memcpy(tx_dest, dest64, 8);
    tx_has_dest = true;
}

bool fb_xbee_has_dest(void)
{
    return tx_has_dest;
}

void fb_xbee_tx_begin(uint16_t payload_len)
{
    uint16_t n = payload_len + FB_XBEE_TX64_HEADER;
    Serial.write((uint8_t)XB_START);
    put_escaped((uint8_t)(n >> 8));
    put_escaped((uint8_t)n);
    tx_sum = 0;
    put_data(XB_TX64);
    put_data(0);                     /* frame id 0: no TX status wanted */
    for (uint8_t i = 0; i < 8; i++)
        put_data(tx_dest[i]);
    put_data(0);                     /* options */
}

void fb_xbee_tx_bytes(const uint8_t *p, uint16_t n)
{
    while (n--)
        put_data(*p++);
}

void fb_xbee_tx_end(void)
{
    put_escaped((uint8_t)(0xFF - tx_sum));
}
