#include <avr/pgmspace.h>
#include <string.h>

#include "fb_sha256.h"

static const uint32_t K[64] PROGMEM = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2,
};

/* one-bit rotates: 5-6 cycles instead of a 32-iteration shift loop */
static inline __attribute__((always_inline)) uint32_t rotr1(uint32_t x)
{
    __asm__("bst %A0, 0\n\tror %D0\n\tror %C0\n\tror %B0\n\tror %A0\n\tbld %D0, 7" : "+r"(x));
    return x;
}

static inline __attribute__((always_inline)) uint32_t rotl1(uint32_t x)
{
    __asm__("lsl %A0\n\trol %B0\n\trol %C0\n\trol %D0\n\tadc %A0, __zero_reg__" : "+r"(x));
    return x;
}

/* byte rotates: register moves */
static inline __attribute__((always_inline)) uint32_t rotr8(uint32_t x) { return (x >> 8) | (x << 24); }
static inline __attribute__((always_inline)) uint32_t rotr16(uint32_t x) { return (x >> 16) | (x << 16); }
static inline __attribute__((always_inline)) uint32_t rotl8(uint32_t x) { return (x << 8) | (x >> 24); }

static inline __attribute__((always_inline)) uint32_t S0(uint32_t x)   /* ROTR 2 ^ ROTR 13 ^ ROTR 22 */
{
    uint32_t r2 = rotr1(rotr1(x));
    uint32_t r13 = rotl1(rotl1(rotl1(rotr16(x))));
    uint32_t r22 = rotl1(rotl1(rotl8(x)));
    return r2 ^ r13 ^ r22;
}

static inline __attribute__((always_inline)) uint32_t S1(uint32_t x)   /* ROTR 6 ^ ROTR 11 ^ ROTR 25 */
{
    uint32_t r8 = rotr8(x);
    uint32_t r6 = rotl1(rotl1(r8));
    uint32_t r11 = rotr1(rotr1(rotr1(r8)));
    uint32_t r25 = rotr1(rotl8(x));
    return r6 ^ r11 ^ r25;
}

static inline __attribute__((always_inline)) uint32_t s0(uint32_t x)   /* ROTR 7 ^ ROTR 18 ^ SHR 3 */
{
    uint32_t r7 = rotl1(rotr8(x));
    uint32_t r18 = rotr1(rotr1(rotr16(x)));
    return r7 ^ r18 ^ (x >> 3);
}

static inline __attribute__((always_inline)) uint32_t s1(uint32_t x)   /* ROTR 17 ^ ROTR 19 ^ SHR 10 */
{
    uint32_t r16 = rotr16(x);
    uint32_t r17 = rotr1(r16);
    uint32_t r19 = rotr1(rotr1(r17));
    return r17 ^ r19 ^ ((x >> 8) >> 2);
}

static inline __attribute__((always_inline)) uint32_t ch(uint32_t e, uint32_t f, uint32_t g) { return g ^ (e & (f ^ g)); }
static inline __attribute__((always_inline)) uint32_t maj(uint32_t a, uint32_t b, uint32_t c) { return (a & b) | (c & (a | b)); }

/* State and message schedule in static memory, eight rounds unrolled with
 * the roles of the eight state words rotating: every state access is one
 * lds/sts at a constant address and the stack frame stays within ldd reach
 * (on the stack the 96 bytes cost a pointer adjustment per access). */
static uint32_t v[8];
static uint32_t w[16];

#define R(a, b, c, d, e, f, g, h)                                                  \
    do {                                                                           \
        uint8_t j = i & 15;                                                        \
        if (i >= 16)                                                               \
            w[j] += s1(w[(j + 14) & 15]) + w[(j + 9) & 15] + s0(w[(j + 1) & 15]);  \
        uint32_t t1 = v[h] + S1(v[e]) + ch(v[e], v[f], v[g]) + pgm_read_dword(&K[i]) + w[j]; \
        v[d] += t1;                                                                \
        v[h] = t1 + S0(v[a]) + maj(v[a], v[b], v[c]);                              \
        i++;                                                                       \
    } while (0)

static void compress(uint32_t *hs, const uint8_t *blk)
{
    for (uint8_t n = 0; n < 16; n++) {
        const uint8_t *p = blk + 4 * n;
        w[n] = ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint16_t)p[2] << 8) | p[3];
    }
    memcpy(v, hs, sizeof(v));
    for (uint8_t i = 0; i < 64;) {
        R(0, 1, 2, 3, 4, 5, 6, 7);
        R(7, 0, 1, 2, 3, 4, 5, 6);
        R(6, 7, 0, 1, 2, 3, 4, 5);
        R(5, 6, 7, 0, 1, 2, 3, 4);
        R(4, 5, 6, 7, 0, 1, 2, 3);
        R(3, 4, 5, 6, 7, 0, 1, 2);
        R(2, 3, 4, 5, 6, 7, 0, 1);
        R(1, 2, 3, 4, 5, 6, 7, 0);
    }
    for (uint8_t n = 0; n < 8; n++)
        hs[n] += v[n];
}

void mavlink_sha256_init(mavlink_sha256_ctx *m)
{
    static const uint32_t H0[8] PROGMEM = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                                           0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    memcpy_P(m->h, H0, sizeof(m->h));
    m->sz = 0;
}

void mavlink_sha256_update(mavlink_sha256_ctx *m, const void *v, uint32_t len)
{
    const uint8_t *p = (const uint8_t *)v;
    while (len--) {
        m->buf[m->sz & 63] = *p++;
        m->sz++;
        if ((m->sz & 63) == 0)
            compress(m->h, m->buf);
    }
}

void fb_sha256_final(mavlink_sha256_ctx *m, uint8_t result[32])
{
    uint32_t bits_hi = m->sz >> 29, bits_lo = m->sz << 3;
    uint8_t pad = 0x80;
    mavlink_sha256_update(m, &pad, 1);
    pad = 0;
    while ((m->sz & 63) != 56)
        mavlink_sha256_update(m, &pad, 1);
    uint8_t len[8] = {(uint8_t)(bits_hi >> 24), (uint8_t)(bits_hi >> 16), (uint8_t)(bits_hi >> 8),
                      (uint8_t)bits_hi, (uint8_t)(bits_lo >> 24), (uint8_t)(bits_lo >> 16),
                      (uint8_t)(bits_lo >> 8), (uint8_t)bits_lo};
    mavlink_sha256_update(m, len, 8);
    for (uint8_t i = 0; i < 8; i++) {
        result[4 * i] = (uint8_t)(m->h[i] >> 24);
        result[4 * i + 1] = (uint8_t)(m->h[i] >> 16);
        result[4 * i + 2] = (uint8_t)(m->h[i] >> 8);
        result[4 * i + 3] = (uint8_t)m->h[i];
    }
}

void mavlink_sha256_final_48(mavlink_sha256_ctx *m, uint8_t result[6])
{
    uint8_t full[32];
    fb_sha256_final(m, full);
    memcpy(result, full, 6);
}
