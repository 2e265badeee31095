/* Onboard switching: the boat draws its own switches from the counts X the
 * ground station broadcasts (docs/protocol.md "Onboard switching"). The C
 * twin of onboard/flotboat/switching.py, same arithmetic in float32 (avr-gcc's
 * double is a float): per-robot rate of leaving task i for neighbour j
 *     a_ij = K[j,i] X_i - beta X_i X_j,  a_ji = K[i,j] X_j - beta X_i X_j,
 *     (max(a_ij, 0) + max(-a_ji, 0)) / X_i      (X_i counted at least 1),
 * one exponential clock of their sum, redrawn whenever the inputs change,
 * xorshift32 seeded from the configuration's seed and the system id.
 * No MAVLink types here: boat.cpp unpacks the messages and passes fields,
 * so this file also builds into the simavr check program (firmware/sim). */
#pragma once
#include <stdint.h>

#include "config.h"

struct fb_sw_report {
    uint32_t time_boot_ms;
    uint16_t switches, epoch;
    uint8_t src, dst;
};

void fb_sw_init(uint8_t sysid);
void fb_sw_on_tasks(uint8_t config, uint8_t n_tasks, uint8_t n_edges, uint32_t seed, float radius,
                    const int16_t *x_mm, const int16_t *y_mm);
void fb_sw_on_edges(uint8_t config, uint8_t n_edges, uint8_t base, const uint8_t *i, const uint8_t *j,
                    const float *k_fwd, const float *k_rev, const float *beta);
void fb_sw_on_counts(uint8_t config, uint16_t epoch, const uint8_t *x, uint8_t flags, uint32_t now);
/* circling: state CIRCLE; going: state GO. Returns the task switched to (the
 * switch is counted and its report filled in), or -1. */
int16_t fb_sw_poll(uint32_t now, uint8_t task, bool going, bool circling, uint32_t uptime_ms);

/* what the boat needs after a switch */
void fb_sw_task_centre(uint8_t task, float *x_m, float *y_m);
float fb_sw_radius(void);              /* m, positive clockwise (MAVLink's sign rule) */
extern struct fb_sw_report fb_sw_last; /* the last switch */
extern uint8_t fb_sw_repeats;          /* telemetry cycles that still repeat it */

/* the pieces, for the check program */
uint32_t fb_sw_seed_state(uint32_t seed, uint8_t sysid);
uint32_t fb_sw_xorshift32(uint32_t s);
uint8_t fb_sw_leave_rates(uint8_t i, const uint8_t *x, uint8_t *dst, float *rate);
float fb_sw_delay_ms(uint32_t state, float total);
