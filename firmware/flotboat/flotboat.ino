/* Flotilla boat firmware for the Arduino Fio (ATmega328P, 8 MHz, 3.3 V).
 *
 * XBee (API mode 2, 802.15.4 RX64/TX64) on the hardware UART at 57,600 baud;
 * two ESCs on pins 9/10 (Timer1). Identity (system id, ground-station
 * address, signing key) from EEPROM. Behaviour: see boat.h and
 * docs/firmware.md; constants: config.h.
 *
 * Between passes the CPU idles (SLEEP_MODE_IDLE) until the next interrupt:
 * a received byte, a sent byte or the millis() tick (Timer0, every 2.048 ms),
 * so it never waits long and wastes no power busy-looping.
 */
#include <Arduino.h>
#include <avr/sleep.h>

#include "boat.h"
#include "config.h"
#include "identity.h"
#include "motors.h"
#include "xbee.h"

void setup()
{
    fb_motors_init();   /* neutral pulses first: ESCs arm on neutral */
    struct fb_identity id;
    fb_identity_load(&id);
    Serial.begin(FB_UART_BAUD);
    fb_boat_init(&id, millis());
    set_sleep_mode(SLEEP_MODE_IDLE);
}

void loop()
{
    int n = Serial.available();
    while (n-- > 0)
        fb_xbee_feed((uint8_t)Serial.read());
    fb_boat_step(millis());
    cli();
    if (!Serial.available()) {   /* no race: sei takes effect after sleep_cpu */
        sleep_enable();
        sei();
        sleep_cpu();
        sleep_disable();
    }
    sei();
}
