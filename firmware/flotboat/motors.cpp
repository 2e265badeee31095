#include <Arduino.h>

#include "config.h"
#include "motors.h"

#if FB_F_CPU_HZ != F_CPU
#error "config.h FB_F_CPU_HZ disagrees with the build's F_CPU"
#endif
#if FB_TIMER1_TOP != FB_F_CPU_HZ / FB_TIMER1_PRESCALER / (2 * FB_PWM_FREQ_HZ)
#error "FB_TIMER1_TOP does not give FB_PWM_FREQ_HZ"
#endif

uint16_t fb_motor_ocr(int16_t permille)
{
    if (permille > FB_MAX_THRUST_PERMILLE)
        permille = FB_MAX_THRUST_PERMILLE;
    else if (permille < -FB_MAX_THRUST_PERMILLE)
        permille = -FB_MAX_THRUST_PERMILLE;
    /* pulse in ns, then OCR = pulse / (2 timer ticks of 1 us), rounded */
    int32_t pulse_ns = (int32_t)FB_PWM_NEUTRAL_US * 1000
                       + (int32_t)permille * FB_PWM_SPAN_US * 1000 / FB_MAX_THRUST_PERMILLE;
    const int32_t ns_per_count = 2L * 1000 * FB_TIMER1_PRESCALER / (FB_F_CPU_HZ / 1000000L);
    return (uint16_t)((pulse_ns + ns_per_count / 2) / ns_per_count);
}

void fb_motors_init(void)
{
    uint16_t neutral = fb_motor_ocr(0);
    TCCR1B = 0;                        /* stop while configuring */
    TCCR1A = 0;
    TCNT1 = 0;
    ICR1 = FB_TIMER1_TOP;
    OCR1A = neutral;
    OCR1B = neutral;
    pinMode(FB_LEFT_MOTOR_PIN, OUTPUT);
    pinMode(FB_RIGHT_MOTOR_PIN, OUTPUT);
    TCCR1A = _BV(COM1A1) | _BV(COM1B1) | _BV(WGM11);   /* non-inverting, mode 10 */
    TCCR1B = _BV(WGM13) | _BV(CS11);                    /* mode 10, clk/8 */
}

void fb_motors_set(int16_t left_permille, int16_t right_permille)
{
    uint16_t a = fb_motor_ocr(left_permille);
    uint16_t b = fb_motor_ocr(right_permille);
    uint8_t sreg = SREG;   /* 16-bit registers share TEMP: write atomically */
    cli();
    OCR1A = a;
    OCR1B = b;
    SREG = sreg;
}
