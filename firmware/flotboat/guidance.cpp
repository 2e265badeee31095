#include <math.h>

#include "config.h"
#include "guidance.h"

#define FB_PI 3.14159265358979f
#define FB_TWO_PI 6.28318530717959f

float fb_wrap_pi(float a)
{
    float r = fmodf(a + FB_PI, FB_TWO_PI);   /* Python's % is a floor modulo */
    if (r < 0.0f)
        r += FB_TWO_PI;
    return r - FB_PI;
}

void fb_circle_command(float x, float y, float yaw, float cx, float cy, float radius,
                       int8_t direction, float speed, bool feed_forward,
                       struct fb_guidance_out *out)
{
    float dx = x - cx;
    float dy = y - cy;
    float dist = sqrtf(dx * dx + dy * dy);
    float bearing = atan2f(dy, dx);
    float k = FB_ORBIT_GAIN_PERMILLE / 1000.0f;
    float course = bearing + direction * (FB_PI / 2 + atanf(k * (dist - radius) / radius));
    float err = fb_wrap_pi(course - yaw);
    float v = speed * cosf(err);
    if (v < 0.0f)
        v = 0.0f;
    float rate = FB_HEADING_GAIN_PERMILLE / 1000.0f * err;
    if (feed_forward)
        rate += direction * v / radius;
    const float lim = FB_MAX_YAW_RATE_MRADPS / 1000.0f;
    if (rate > lim)
        rate = lim;
    else if (rate < -lim)
        rate = -lim;
    out->speed_mps = v;
    out->yaw_rate_rps = rate;
    out->dist_m = dist;
}

static int16_t dead_band(int16_t t)
{
    if (t > -FB_DEAD_BAND_PERMILLE && t < FB_DEAD_BAND_PERMILLE)
        return 0;
    return t;
}

void fb_mix(float speed, float yaw_rate, int16_t *left, int16_t *right)
{
    float fwd = speed * 1000.0f / FB_FULL_SPEED_MMPS;
    float turn = yaw_rate * 1000.0f / FB_FULL_YAW_RATE_MRADPS;
    if (turn > 1.0f)
        turn = 1.0f;
    else if (turn < -1.0f)
        turn = -1.0f;
    float room = 1.0f - fabsf(turn);
    if (fwd > room)
        fwd = room;
    else if (fwd < -room)
        fwd = -room;
    *left = dead_band((int16_t)lroundf((fwd - turn) * FB_MAX_THRUST_PERMILLE));
    *right = dead_band((int16_t)lroundf((fwd + turn) * FB_MAX_THRUST_PERMILLE));
}
