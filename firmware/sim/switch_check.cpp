/* Test program for fb_switching.cpp under simavr (tests/test_onboard_switching_firmware.py):
 * answers requests on UART0 (1 Mbaud: UBRR 0 with U2X at 8 MHz), little-endian:
 *   'R' n_tasks n_edges {a b kf:f32 kr:f32 beta:f32} x[n_tasks] task
 *       -> 'r' n {dst rate:f32}      per-robot rates of leaving task (fb_sw_leave_rates)
 *   'D' seed:u32 sysid total:f32 count
 *       -> 'd' {state:u32 delay_ms:f32} x count   (fb_sw_seed_state, then xorshift32 + delay) */
#include <avr/io.h>
#include <stdint.h>
#include <string.h>

#include "fb_switching.h"

static uint8_t get(void)
{
    while (!(UCSR0A & _BV(RXC0)))
        ;
    return UDR0;
}

static void put(uint8_t b)
{
    while (!(UCSR0A & _BV(UDRE0)))
        ;
    UDR0 = b;
}

static void get_n(void *p, uint8_t n)
{
    uint8_t *b = (uint8_t *)p;
    while (n--)
        *b++ = get();
}

static void put_n(const void *p, uint8_t n)
{
    const uint8_t *b = (const uint8_t *)p;
    while (n--)
        put(*b++);
}

static void rates(void)
{
    uint8_t n_tasks = get(), n_edges = get();
    uint8_t a[FB_SWITCH_MAX_EDGES], b[FB_SWITCH_MAX_EDGES];
    float kf[FB_SWITCH_MAX_EDGES], kr[FB_SWITCH_MAX_EDGES], beta[FB_SWITCH_MAX_EDGES];
    for (uint8_t k = 0; k < n_edges; k++) {
        a[k] = get();
        b[k] = get();
        get_n(&kf[k], 4);
        get_n(&kr[k], 4);
        get_n(&beta[k], 4);
    }
    uint8_t x[FB_SWITCH_MAX_TASKS];
    get_n(x, n_tasks);
    uint8_t task = get();
    static const int16_t zero[FB_SWITCH_MAX_TASKS] = {0};
    fb_sw_init(1);
    fb_sw_on_tasks(1, n_tasks, n_edges, 0, 1.0f, zero, zero);
    for (uint8_t base = 0; base < n_edges; base += FB_SWITCH_EDGES_PER_MESSAGE)
        fb_sw_on_edges(1, n_edges, base, a + base, b + base, kf + base, kr + base, beta + base);
    uint8_t dst[FB_SWITCH_MAX_EDGES];
    float r[FB_SWITCH_MAX_EDGES];
    uint8_t n = fb_sw_leave_rates(task, x, dst, r);
    put('r');
    put(n);
    for (uint8_t k = 0; k < n; k++) {
        put(dst[k]);
        put_n(&r[k], 4);
    }
}

static void draws(void)
{
    uint32_t seed;
    float total;
    get_n(&seed, 4);
    uint8_t sysid = get();
    get_n(&total, 4);
    uint8_t count = get();
    uint32_t s = fb_sw_seed_state(seed, sysid);
    put('d');
    while (count--) {
        s = fb_sw_xorshift32(s);
        float ms = fb_sw_delay_ms(s, total);
        put_n(&s, 4);
        put_n(&ms, 4);
    }
}

int main(void)
{
    UBRR0 = 0;
    UCSR0A = _BV(U2X0);
    UCSR0B = _BV(TXEN0) | _BV(RXEN0);
    for (;;) {
        uint8_t op = get();
        if (op == 'R')
            rates();
        else if (op == 'D')
            draws();
        else
            put('?');
    }
}
