/* Circle guidance and thrust mixing for a differential-drive boat (float, SI
 * units): the same laws as onboard/flotboat/guidance.py.
 *
 * Course for a circle of radius R around (cx, cy), turning `direction` +1
 * counter-clockwise / -1 clockwise seen from above (z up):
 *     course = bearing_from_centre + direction * (pi/2 + atan(k (d - R) / R))
 * yaw rate = heading gain * wrapped course error (+ direction * v / R on the
 * circle), limited; speed cut by cos(course error), never negative.
 */
#pragma once
#include <stdint.h>

struct fb_guidance_out {
    float speed_mps;
    float yaw_rate_rps;
    float dist_m;          /* distance to the centre */
};

float fb_wrap_pi(float a);
void fb_circle_command(float x, float y, float yaw, float cx, float cy, float radius,
                       int8_t direction, float speed, bool feed_forward,
                       struct fb_guidance_out *out);
/* (left, right) thrust in per mille for a speed (m/s) and yaw rate (rad/s). */
void fb_mix(float speed, float yaw_rate, int16_t *left, int16_t *right);
