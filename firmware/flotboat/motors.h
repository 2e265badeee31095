/* Two bidirectional ESCs on Timer1: OC1A = pin 9 (left), OC1B = pin 10 (right).
 *
 * Phase-correct PWM with TOP = ICR1 (WGM mode 10), prescaler 8: at 8 MHz the
 * timer counts microseconds, the period is 2 * TOP us (50 Hz) and the pulse
 * is 2 * OCR1x us. -1000..+1000 per mille maps to 1100..1900 us (neutral
 * 1500 us = OCR 750); the resolution is 2 us, i.e. 5 per mille.
 */
#pragma once
#include <stdint.h>

void fb_motors_init(void);
void fb_motors_set(int16_t left_permille, int16_t right_permille);
/* OCR1x value of a thrust command (what fb_motors_set writes). */
uint16_t fb_motor_ocr(int16_t permille);
