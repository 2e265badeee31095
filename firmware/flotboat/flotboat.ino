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
#include <avr/wdt.h>

#include "boat.h"
#include "config.h"
#include "identity.h"
#include "motors.h"
#include "xbee.h"

#if FB_WATCHDOG_MS != 1000
#error "FB_WATCHDOG_MS: the AVR watchdog offers 15, 30, 60, 120, 250, 500, 1000, 2000... ms; set WDTO_ below"
#endif

/* After a watchdog reset the WDT stays on (at its shortest period): switch
 * it off before the C runtime and the Arduino init() run. */
void fb_wdt_off(void) __attribute__((naked, used, section(".init3")));
void fb_wdt_off(void)
{
    MCUSR = 0;
    wdt_disable();
}

void setup()
{
    fb_motors_init();   /* neutral pulses first: ESCs arm on neutral */
    struct fb_identity id;
    fb_identity_load(&id);
    Serial.begin(FB_UART_BAUD);
    fb_boat_init(&id, millis());
    set_sleep_mode(SLEEP_MODE_IDLE);
    wdt_enable(WDTO_1S);   /* FB_WATCHDOG_MS */
}

void loop()
{
    wdt_reset();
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
