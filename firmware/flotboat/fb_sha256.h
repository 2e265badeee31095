/* SHA-256 for MAVLink 2 signing, fast on the AVR, through the hook the
 * generated mavlink_sha256.h offers (HAVE_MAVLINK_SHA256: "allow
 * implementation to provide their own sha256 with the same API").
 *
 * The generated implementation rotates 32-bit words by arbitrary bit
 * counts, which avr-gcc turns into bit-at-a-time loops: 21 ms per 64-byte
 * block at 8 MHz, so a signed pose relay (2 blocks) every 50 ms would take
 * most of the CPU and overrun the UART. Here every rotation is a byte move
 * plus at most three one-bit rotates, the state lives in static memory with
 * eight rounds unrolled, and the round constants stay in flash (the
 * generated table takes 256 B of SRAM): 6.65 ms per block.
 */
#pragma once
#include <stdint.h>

#define HAVE_MAVLINK_SHA256

typedef struct {
    uint32_t h[8];
    uint8_t buf[64];
    uint32_t sz;   /* bytes hashed so far */
} mavlink_sha256_ctx;

void mavlink_sha256_init(mavlink_sha256_ctx *m);
void mavlink_sha256_update(mavlink_sha256_ctx *m, const void *v, uint32_t len);
/* First 48 bits of the digest (what a MAVLink signature carries). */
void mavlink_sha256_final_48(mavlink_sha256_ctx *m, uint8_t result[6]);
/* The whole 32-byte digest (for tests). */
void fb_sha256_final(mavlink_sha256_ctx *m, uint8_t result[32]);
