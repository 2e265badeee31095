/* Circle guidance and thrust mixing for a differential-drive boat (float, SI
 * units): the same laws and constants as onboard/flotboat/guidance.py (see
 * its docstring and docs/onboard.md "Guidance").
 *
 * The boat knows only its pose: fb_guidance_observe() takes each new pose
 * and keeps filtered estimates (yaw rate, velocity over ground);
 * fb_guidance_command() gives the thrusts: vector field with a bounded
 * integral of the radial error, speed schedule by radius (sqrt R) with a
 * governor that slows the circle while the turn is near saturation, PD on
 * the heading through the steady-state hull map (skeg yaw damping included),
 * surge-priority mixer with square-root thrust, reverse-thrust and ESC
 * dead-band compensation.
 */
#pragma once
#include <stdint.h>

struct fb_guidance {
    bool have;
    float px, py, pyaw;    /* last pose: m, m, rad */
    float fx, fy;          /* low-passed position, m */
    float vx, vy;          /* velocity over ground, m/s */
    float rate;            /* yaw rate, rad/s */
    float integ;           /* course offset integrated from the radial error, rad */
    float share;           /* governor: share of the scheduled circle speed */
};

float fb_wrap_pi(float a);
void fb_guidance_reset(struct fb_guidance *g);
void fb_guidance_new_task(struct fb_guidance *g);
void fb_guidance_observe(struct fb_guidance *g, float x, float y, float yaw, float dt);
/* (left, right) per mille; returns the distance to the centre (m). */
float fb_guidance_command(struct fb_guidance *g, float cx, float cy, float radius,
                          int8_t direction, float speed, bool circling, float dt,
                          int16_t *left, int16_t *right);
/* (left, right) per mille for a surge and a differential force (units of one
 * thruster's full forward thrust), surge first. */
void fb_mix_forces(float fwd, float turn, int16_t *left, int16_t *right);
