#include <math.h>
#include <string.h>

#include "fb_switching.h"

#define FLAG_ENABLED 1        /* FLOTILLA_COUNTS_FLAGS_ENABLED */
#define FLAG_SETTLED_ONLY 2   /* FLOTILLA_COUNTS_FLAGS_SETTLED_ONLY */
#define UNIT (1.0f / 16777216.0f)

struct fb_edge {
    uint8_t a, b;
    float kf, kr, beta;   /* K[b,a], K[a,b] (1/s), beta (1/(s*robot)) */
};

static struct {
    uint8_t sysid, config, n_tasks, n_edges, missing, flags, drawn_task;
    bool have_counts, armed, due_switch, have_due;
    float radius;
    uint16_t epoch;
    uint32_t rng, counts_at, due;
    uint16_t switches;
    int16_t px[FB_SWITCH_MAX_TASKS], py[FB_SWITCH_MAX_TASKS];   /* mm */
    uint8_t x[FB_SWITCH_MAX_TASKS];
    uint8_t have_edge;    /* bit k: edge k received */
    struct fb_edge e[FB_SWITCH_MAX_EDGES];
} S;

struct fb_sw_report fb_sw_last;
uint8_t fb_sw_repeats;

uint32_t fb_sw_xorshift32(uint32_t s)
{
    s ^= s << 13;
    s ^= s >> 17;
    s ^= s << 5;
    return s;
}

uint32_t fb_sw_seed_state(uint32_t seed, uint8_t sysid)
{
    uint32_t h = seed ^ ((uint32_t)sysid * 0x9E3779B9UL);
    h ^= h >> 16;
    h *= 0x85EBCA6BUL;
    h ^= h >> 13;
    h *= 0xC2B2AE35UL;
    h ^= h >> 16;
    return h ? h : 0x6D2B79F5UL;
}

void fb_sw_init(uint8_t sysid)
{
    memset(&S, 0, sizeof(S));
    S.sysid = sysid;
    fb_sw_repeats = 0;
}

void fb_sw_on_tasks(uint8_t config, uint8_t n_tasks, uint8_t n_edges, uint32_t seed, float radius,
                    const int16_t *x_mm, const int16_t *y_mm)
{
    if (config == S.config || config == 0)
        return;
    if (n_tasks < 1 || n_tasks > FB_SWITCH_MAX_TASKS || n_edges < 1 || n_edges > FB_SWITCH_MAX_EDGES)
        return;
    S.config = config;
    S.n_tasks = n_tasks;
    S.n_edges = n_edges;
    S.missing = n_edges;
    S.have_edge = 0;
    S.radius = radius;
    memcpy(S.px, x_mm, sizeof(S.px));
    memcpy(S.py, y_mm, sizeof(S.py));
    S.rng = fb_sw_seed_state(seed, S.sysid);
    S.have_counts = false;
    S.armed = false;
}

void fb_sw_on_edges(uint8_t config, uint8_t n_edges, uint8_t base, const uint8_t *i, const uint8_t *j,
                    const float *k_fwd, const float *k_rev, const float *beta)
{
    if (config != S.config || n_edges != S.n_edges)
        return;
    for (uint8_t s = 0; s < FB_SWITCH_EDGES_PER_MESSAGE; s++) {
        uint8_t k = (uint8_t)(base + s);
        if (k >= S.n_edges)
            break;
        if (i[s] >= S.n_tasks || j[s] >= S.n_tasks || i[s] == j[s])
            continue;
        if (!(S.have_edge & (1u << k))) {
            S.have_edge |= (uint8_t)(1u << k);
            S.missing--;
        }
        struct fb_edge *e = &S.e[k];
        e->a = i[s];
        e->b = j[s];
        e->kf = k_fwd[s];
        e->kr = k_rev[s];
        e->beta = beta[s];
    }
    S.armed = false;
}

void fb_sw_on_counts(uint8_t config, uint16_t epoch, const uint8_t *x, uint8_t flags, uint32_t now)
{
    if (config != S.config || S.missing)
        return;
    S.counts_at = now;
    if (flags != S.flags) {
        S.flags = flags;
        S.armed = false;
    }
    if (!S.have_counts || epoch != S.epoch) {
        memcpy(S.x, x, S.n_tasks);
        S.epoch = epoch;
        S.have_counts = true;
        S.armed = false;
    }
}

uint8_t fb_sw_leave_rates(uint8_t i, const uint8_t *x, uint8_t *dst, float *rate)
{
    float xi = x[i] ? (float)x[i] : 1.0f;
    uint8_t n = 0;
    for (uint8_t k = 0; k < S.n_edges; k++) {
        const struct fb_edge *e = &S.e[k];
        uint8_t j;
        float k_out, k_in;
        if (e->a == i) {
            j = e->b;
            k_out = e->kf;
            k_in = e->kr;
        } else if (e->b == i) {
            j = e->a;
            k_out = e->kr;
            k_in = e->kf;
        } else {
            continue;
        }
        float xj = (float)x[j];
        float both = e->beta * xi * xj;
        float a_out = k_out * xi - both;   /* raw rate of i -> j */
        float a_in = k_in * xj - both;     /* raw rate of j -> i: reversed when negative */
        float r = 0.0f;
        if (a_out > 0.0f)
            r += a_out;
        if (a_in < 0.0f)
            r -= a_in;
        dst[n] = j;
        rate[n] = r / xi;
        n++;
    }
    return n;
}

float fb_sw_delay_ms(uint32_t state, float total)
{
    return -logf((float)((state >> 8) + 1) * UNIT) / total * 1000.0f;
}

static bool eligible(uint32_t now, uint8_t task, bool going, bool circling)
{
    if (!S.have_counts)
        return false;
    if ((uint32_t)(now - S.counts_at) > FB_SWITCH_COUNTS_TIMEOUT_MS) {
        S.have_counts = false;   /* stale: wait for fresh counts (no wrap-around later) */
        return false;
    }
    if (!(S.flags & FLAG_ENABLED) || task >= S.n_tasks)
        return false;
    return circling || (going && !(S.flags & FLAG_SETTLED_ONLY));
}

static float __attribute__((noinline)) total_rate(uint8_t task, uint8_t *dst, float *rate, uint8_t *n)
{
    *n = fb_sw_leave_rates(task, S.x, dst, rate);
    float total = 0.0f;
    for (uint8_t k = 0; k < *n; k++)
        total += rate[k];
    return total;
}

static void __attribute__((noinline)) draw(uint32_t now, uint8_t task)
{
    uint8_t dst[FB_SWITCH_MAX_EDGES], n;
    float rate[FB_SWITCH_MAX_EDGES];
    S.armed = true;
    S.drawn_task = task;
    float total = total_rate(task, dst, rate, &n);
    if (!(total > 0.0f)) {
        S.have_due = false;
        return;
    }
    S.rng = fb_sw_xorshift32(S.rng);
    float ms = fb_sw_delay_ms(S.rng, total);
    S.have_due = true;
    if (ms >= (float)FB_SWITCH_MAX_DELAY_MS) {
        S.due = now + FB_SWITCH_MAX_DELAY_MS;
        S.due_switch = false;
    } else {
        S.due = now + (uint32_t)ms;
        S.due_switch = true;
    }
}

int16_t fb_sw_poll(uint32_t now, uint8_t task, bool going, bool circling, uint32_t uptime_ms)
{
    if (!eligible(now, task, going, circling)) {
        S.armed = false;
        S.have_due = false;
        return -1;
    }
    if (!S.armed || task != S.drawn_task)
        draw(now, task);
    if (!S.have_due || (int32_t)(now - S.due) < 0)
        return -1;
    if (!S.due_switch) {
        draw(now, task);
        return -1;
    }
    uint8_t dst[FB_SWITCH_MAX_EDGES], n;
    float rate[FB_SWITCH_MAX_EDGES];
    float total = total_rate(task, dst, rate, &n);
    S.rng = fb_sw_xorshift32(S.rng);
    float u = (float)(S.rng >> 8) * UNIT * total;
    float cum = 0.0f;
    int16_t pick = -1;
    for (uint8_t k = 0; k < n; k++) {
        if (rate[k] > 0.0f) {
            cum += rate[k];
            pick = dst[k];
            if (u < cum)
                break;
        }
    }
    if (pick < 0)
        return -1;
    if (S.x[task])
        S.x[task]--;
    S.x[pick]++;
    S.switches++;
    fb_sw_last.time_boot_ms = uptime_ms;
    fb_sw_last.switches = S.switches;
    fb_sw_last.epoch = S.epoch;
    fb_sw_last.src = task;
    fb_sw_last.dst = (uint8_t)pick;
    fb_sw_repeats = FB_SWITCH_REPORT_REPEATS;
    S.armed = false;
    return pick;
}

void fb_sw_task_centre(uint8_t task, float *x_m, float *y_m)
{
    *x_m = S.px[task] / 1000.0f;
    *y_m = S.py[task] / 1000.0f;
}

float fb_sw_radius(void)
{
    return S.radius;
}
