/* Test program for fb_sha256.cpp under simavr (tests/test_firmware_build.py):
 * hashes the bytes i * 7 + 3 (i = 0..199) for every length 0..199 and sends
 * each 32-byte digest on UART0, then the 6-byte MAVLink truncation of the
 * last one. The test compares them with hashlib. */
#include <avr/io.h>
#include <stdint.h>

#include "fb_sha256.h"

static void put(uint8_t b)
{
    while (!(UCSR0A & _BV(UDRE0)))
        ;
    UDR0 = b;
}

int main(void)
{
    static uint8_t buf[200];
    uint8_t out[32];
    for (uint8_t i = 0; i < 200; i++)
        buf[i] = (uint8_t)(i * 7 + 3);
    UBRR0 = 0;
    UCSR0A = _BV(U2X0);
    UCSR0B = _BV(TXEN0);
    mavlink_sha256_ctx ctx;
    for (uint8_t n = 0; n < 200; n++) {
        mavlink_sha256_init(&ctx);
        /* in two pieces, as the signing code feeds key, header, payload... */
        mavlink_sha256_update(&ctx, buf, n / 3);
        mavlink_sha256_update(&ctx, buf + n / 3, n - n / 3);
        fb_sha256_final(&ctx, out);
        for (uint8_t i = 0; i < 32; i++)
            put(out[i]);
    }
    mavlink_sha256_init(&ctx);
    mavlink_sha256_update(&ctx, buf, 199);
    mavlink_sha256_final_48(&ctx, out);
    for (uint8_t i = 0; i < 6; i++)
        put(out[i]);
    for (;;)
        ;
}
