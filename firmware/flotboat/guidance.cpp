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

static float clampf(float v, float lo, float hi)
{
    if (v < lo)
        return lo;
    if (v > hi)
        return hi;
    return v;
}

static float circle_speed(float radius, float speed)
{
    float top = FB_CIRCLE_SPEED_MMPS / 1000.0f;
    if (speed > 0.0f && speed < top)
        top = speed;
    float sched = FB_CIRCLE_SPEED_PER_SQRT_M / 1000.0f * sqrtf(radius);
    return sched < top ? sched : top;
}

static float surge_force(float v)
{
    float s = v * 1000.0f / FB_FULL_SPEED_MMPS;
    const float lin = FB_SURGE_DRAG_LINEAR_PERMILLE / 1000.0f;
    return 2.0f * (lin * s + (1.0f - lin) * s * fabsf(s));
}

/* spin-on-the-spot map plus the skeg's yaw damping, which grows with the speed */
static float yaw_force(float r, float u)
{
    float s = r * 1000.0f / FB_SPIN_RATE_MRADPS;
    const float lin = FB_YAW_DRAG_LINEAR_PERMILLE / 1000.0f;
    return (1.0f + FB_REVERSE_THRUST_PERMILLE / 1000.0f) * (lin * s + (1.0f - lin) * s * fabsf(s))
           + FB_YAW_SKEG_DAMPING_MILLI / 1000.0f * fabsf(u) * r;
}

static int16_t permille(float f)
{
    float n;
    if (f >= 0.0f)
        n = sqrtf(f);
    else
        n = -sqrtf(-f * 1000.0f / FB_REVERSE_THRUST_PERMILLE);
    if (n == 0.0f)
        return 0;
    float t = FB_ESC_DEAD_BAND_PERMILLE + fabsf(n) * (FB_MAX_THRUST_PERMILLE - FB_ESC_DEAD_BAND_PERMILLE);
    if (t > FB_MAX_THRUST_PERMILLE)
        t = FB_MAX_THRUST_PERMILLE;
    int16_t i = (int16_t)(t + 0.5f);
    if (i < FB_DEAD_BAND_PERMILLE)
        return 0;
    return n > 0.0f ? i : -i;
}

static float surge_clamped(float fwd)
{
    const float rev = FB_REVERSE_THRUST_PERMILLE / 1000.0f;
    return clampf(fwd, -2.0f * rev, 2.0f);
}

/* largest |differential force| both thrusters can add to a surge force fwd */
static float turn_room(float fwd)
{
    const float rev = FB_REVERSE_THRUST_PERMILLE / 1000.0f;
    fwd = surge_clamped(fwd);
    float room = 2.0f - fwd;
    if (fwd + 2.0f * rev < room)
        room = fwd + 2.0f * rev;
    return room;
}

void fb_mix_forces(float fwd, float turn, int16_t *left, int16_t *right)
{
    float room = turn_room(fwd);
    fwd = surge_clamped(fwd);
    turn = clampf(turn, -room, room);
    *left = permille(0.5f * (fwd - turn));
    *right = permille(0.5f * (fwd + turn));
}

void fb_guidance_reset(struct fb_guidance *g)
{
    g->have = false;
    g->px = g->py = g->pyaw = g->fx = g->fy = 0.0f;
    g->vx = g->vy = g->rate = g->integ = 0.0f;
    g->share = 1.0f;
}

void fb_guidance_new_task(struct fb_guidance *g)
{
    g->integ = 0.0f;
}

void fb_guidance_observe(struct fb_guidance *g, float x, float y, float yaw, float dt)
{
    if (!g->have || !(dt > 0.0f && dt <= FB_POSE_GAP_RESET_MS / 1000.0f)) {
        g->have = true;
        g->px = g->fx = x;
        g->py = g->fy = y;
        g->pyaw = yaw;
        g->vx = g->vy = g->rate = 0.0f;
        return;
    }
    float a = dt / (FB_RATE_FILTER_MS / 1000.0f + dt);
    g->rate += a * (fb_wrap_pi(yaw - g->pyaw) / dt - g->rate);
    float b = dt / (FB_VELOCITY_FILTER_MS / 1000.0f + dt);
    float fx = g->fx + b * (x - g->fx);
    float fy = g->fy + b * (y - g->fy);
    g->vx += b * ((fx - g->fx) / dt - g->vx);
    g->vy += b * ((fy - g->fy) / dt - g->vy);
    g->fx = fx;
    g->fy = fy;
    g->px = x;
    g->py = y;
    g->pyaw = yaw;
}

float fb_guidance_command(struct fb_guidance *g, float cx, float cy, float radius,
                          int8_t direction, float speed, bool circling, float dt,
                          int16_t *left, int16_t *right)
{
    float yaw = g->pyaw;
    float dx = g->px - cx;
    float dy = g->py - cy;
    float dist = sqrtf(dx * dx + dy * dy);
    float err_r = dist - radius;
    const float band = FB_CAPTURE_BAND_MM / 1000.0f;
    const float k = FB_ORBIT_GAIN_PERMILLE / 1000.0f;
    float course = atan2f(dy, dx) + direction * (FB_PI / 2 + atanf(k * err_r / radius) + g->integ);
    float herr = fb_wrap_pi(course - yaw);
    float u = g->vx * cosf(yaw) + g->vy * sinf(yaw);
    float vc = circle_speed(radius, speed) * g->share;
    float v;
    if (circling) {
        v = vc;
    } else {
        float top = FB_GO_SPEED_MMPS / 1000.0f;
        if (speed > 0.0f && speed < top)
            top = speed;
        v = vc + FB_GO_SLOWDOWN_PER_S / 1000.0f * fabsf(err_r);
        if (v > top)
            v = top;
        if (v < vc)
            v = vc;
    }
    float cos_e = cosf(herr);
    v = cos_e > 0.0f ? v * cos_e * cos_e * cos_e : 0.0f;   /* turn first, then run */
    float rate = FB_HEADING_GAIN_PERMILLE / 1000.0f * herr;
    if (fabsf(err_r) < 2.0f * band)
        rate += direction * v / radius;
    const float rlim = FB_MAX_YAW_RATE_MRADPS / 1000.0f;
    rate = clampf(rate, -rlim, rlim);
    float turn = yaw_force(rate, u) + FB_RATE_GAIN_PERMILLE / 1000.0f * (rate - g->rate);
    float fwd = surge_force(v) + FB_SPEED_GAIN_PERMILLE / 1000.0f * (v - u);
    if (circling) {
        float room = turn_room(fwd);
        if (fabsf(turn) > FB_TURN_SHARE_PERMILLE / 1000.0f * room)   /* near saturation: slow down */
            g->share -= FB_GOVERNOR_DOWN_PER_S / 1000.0f * dt;
        else
            g->share += FB_GOVERNOR_UP_PER_S / 1000.0f * dt;
        g->share = clampf(g->share, FB_GOVERNOR_MIN_PERMILLE / 1000.0f, 1.0f);
        if (err_r > -band && err_r < band && fabsf(turn) < room) {   /* saturated: the integral holds */
            const float lim = FB_INTEGRAL_LIMIT_MRAD / 1000.0f;
            g->integ = clampf(g->integ + FB_INTEGRAL_GAIN_PERMILLE / 1000.0f * k * err_r / radius * dt,
                              -lim, lim);
        }
    }
    fb_mix_forces(fwd, turn, left, right);
    return dist;
}
