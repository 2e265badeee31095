/* flotsim: run the boat firmware under simavr with UART0 on a private pty.
 *
 * Unlike simavr's stock uart_pty part (one fixed link name shared by every
 * run, a polling thread, hangs on shutdown) this harness:
 *  - opens its own pseudo-terminal (openpty) and prints "pty PATH" as the
 *    first line on stdout, for the client (pyserial, pymavlink) to open;
 *  - waits for the client to open the pty before the CPU starts;
 *  - bridges UART0 both ways through simavr's IRQs: UART_IRQ_OUTPUT bytes go
 *    to the pty, pty bytes are fed to UART_IRQ_INPUT only while the UART
 *    says it can take them (UART_IRQ_OUT_XON / UART_IRQ_OUT_XOFF);
 *  - runs flat out (default) or paced to the wall clock (--paced);
 *  - stops at a simulated-time limit (--limit-ms);
 *  - reads the motors AT THE PINS: D9 = PB1/OC1A (left), D10 = PB2/OC1B
 *    (right) carry a pulse train only when, as on the ATmega328P, the pin's
 *    DDRB bit makes it an output, the COM1x bits connect the compare output
 *    to it, and Timer1 runs (CS1x != 0, PRR's PRTIM1 clear); the pulse width
 *    and period follow the waveform mode (WGM13:0, TOP, OCR1x, prescaler).
 *    Otherwise the pin holds a level (a plain output driven by PORTB, an
 *    input, a stopped timer): no pulse, printed -1.  simavr 1.6 raises no
 *    PWM pin events in phase-correct mode, so this is derived from the
 *    registers the way the datasheet's waveform generator does;
 *  - counts resets (the program counter back at the reset vector: a
 *    watchdog reset, a jump to 0) and keeps MCUSR as it was at the last one
 *    (WDRF = 0x08 for the watchdog), before the firmware clears it;
 *  - --bootloader HEX loads a bootloader image (Intel hex) into flash next
 *    to the ELF and, with the high fuse's BOOTRST programmed (--hfuse,
 *    default the Fio's 0xDA), makes the boot section's start the reset
 *    vector, as on the chip: resets then count entries to the bootloader,
 *    and application starts (the PC at 0) are counted apart (`boots`).
 *
 * Free-running mode: prints "motors T_US OCR1A OCR1B icr1 ICR1 pins HIGH9_NS
 * HIGH10_NS resets N" every --log-ms of simulated time, ends with "done T_US"
 * at the limit or "closed T_US" when the client closes the pty.
 *
 * Lock-step mode (--lockstep), for tests that must tie scenario time to
 * simulated time: commands, one per line, on stdin:
 *     run T_US RX_TOTAL   wait until RX_TOTAL bytes in all have come from the
 *                         pty (so nothing the client wrote is still in the
 *                         kernel), then simulate up to T_US microseconds of
 *                         simulated time; replies one line of 12 fields
 *                         "at T_US CYCLE OCR1A OCR1B TX_TOTAL
 *                          HIGH9_NS PERIOD9_NS HIGH10_NS PERIOD10_NS
 *                          RESETS MCUSR_AT_LAST_RESET(hex)"
 *                         (TX_TOTAL: UART bytes sent by the AVR so far; the
 *                         client reads the pty until it has them all; a pin
 *                         without a pulse train says -1 -1)
 *                         With --uart-stdio a 13th field follows: the UART
 *                         bytes sent since the last reply, in hex ("-": none)
 *     rx HEX              (--uart-stdio only) bytes arriving at the UART, as
 *                         if read from the pty; no reply.  RX_TOTAL of the
 *                         next run counts them
 *     peek ADDR N         replies "mem ADDR" and N data-space bytes in hex
 *                         (registers, SRAM), e.g. to check WDTCSR
 *     poke ADDR B0 B1 ..  writes up to 8 bytes (hex) at data address ADDR
 *                         between two runs, replies "ok ADDR" (e.g. to move
 *                         timer0_millis: a long silence across the wrap)
 *     pc ADDR             moves the program counter to byte address ADDR, as
 *                         a program gone astray would (e.g. to a `rjmp .`:
 *                         the watchdog is then no longer fed); replies "ok pc"
 *     reset FLAGS         a reset from outside (the RESET pin: FLAGS 0x02 =
 *                         EXTRF, as the reset button or an uploader's DTR
 *                         pulse give); MCUSR gets FLAGS; replies "ok reset"
 *     boots               replies "boots RESETS APP_STARTS": resets (entries
 *                         at the reset vector) and jumps to the application
 *                         at address 0 (the same count without a bootloader)
 *     quit
 * --uart-stdio (with --lockstep) replaces the pty: no pty is opened, nobody
 * is waited for, the first line is "uart stdio", and the UART's bytes travel
 * in the rx command and the run reply (fewer system calls per step; the
 * bytes enter the UART at the same simulated times as through the pty).
 * Everything else on stdout is one line per event; diagnostics go to stderr.
 * Exit status: 0 done, 1 usage/setup error, 2 client timeout, 3 AVR crashed.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_hex.h>
#include <sim_io.h>
#include <avr_uart.h>
#include <avr_eeprom.h>

/* ATmega328P data-space addresses (datasheet, register summary) */
#define ADDR_DDRB   0x24
#define ADDR_MCUSR  0x54
#define ADDR_PRR    0x64
#define ADDR_TCCR1A 0x80
#define ADDR_TCCR1B 0x81
#define ADDR_ICR1L  0x86
#define ADDR_OCR1AL 0x88
#define ADDR_OCR1BL 0x8A
#define PRR_PRTIM1  3
#define DDB_OC1A    1   /* PB1 = Arduino D9 */
#define DDB_OC1B    2   /* PB2 = Arduino D10 */

#define QCAP 65536

struct queue {
    uint8_t buf[QCAP];
    size_t head, len;
};

static struct queue rxq;   /* pty -> AVR */
static struct queue txq;   /* AVR -> pty */
static uint64_t rx_total;  /* bytes read from the pty */
static uint64_t tx_total;  /* bytes the AVR sent */
static int uart_off = 1;   /* XOFF: the UART cannot take input now */
static avr_irq_t *irq_input;
static int master = -1;
static avr_t *avr;
static uint64_t resets;          /* times the PC came back to the reset vector */
static uint8_t reset_mcusr;      /* MCUSR right then (before .init3 clears it) */
static uint64_t app_starts;      /* times the PC reached address 0 (the application's reset vector) */

static void die(int code, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "flotsim: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
    exit(code);
}

static int q_push(struct queue *q, uint8_t b)
{
    if (q->len == QCAP)
        return 0;
    q->buf[(q->head + q->len) % QCAP] = b;
    q->len++;
    return 1;
}

static void logger(avr_t *a, const int level, const char *fmt, va_list ap)
{
    (void)a;
    if (level <= LOG_ERROR)
        vfprintf(stderr, fmt, ap);
}

static void feed_uart(void)
{
    while (!uart_off && rxq.len) {
        uint8_t b = rxq.buf[rxq.head];
        rxq.head = (rxq.head + 1) % QCAP;
        rxq.len--;
        avr_raise_irq(irq_input, b);   /* may call on_xoff() re-entrantly */
    }
}

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (!q_push(&txq, (uint8_t)value))
        die(2, "pty client does not read: %d bytes of AVR output pending", QCAP);
    tx_total++;
}

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    uart_off = 0;
    feed_uart();
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    uart_off = 1;
}

static void no_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    (void)how_long;   /* never usleep: time is simulated, pacing is ours */
}

static uint16_t reg16(unsigned lo_addr)
{
    return (uint16_t)(avr->data[lo_addr] | (avr->data[lo_addr + 1] << 8));
}

/* What the waveform generator puts on OC1A (ch 0, D9) or OC1B (ch 1, D10):
 * a periodic pulse (high and period in ns), or no pulse (-1, -1: the pin
 * holds a level or is not driven).  ATmega328P datasheet, 16-bit
 * Timer/Counter1: compare output modes (tables 15-1..15-4), waveform
 * generation modes (table 15-5), phase-correct high time 2 * OCR1x ticks. */
struct wave {
    long long high_ns, period_ns;
};

static struct wave oc1_wave(int ch)
{
    static const unsigned prescale[8] = {0, 1, 8, 64, 256, 1024, 0, 0};  /* 6, 7: T1 pin clock */
    struct wave none = {-1, -1};
    uint8_t tccr1a = avr->data[ADDR_TCCR1A], tccr1b = avr->data[ADDR_TCCR1B];
    if (!(avr->data[ADDR_DDRB] & (1u << (ch ? DDB_OC1B : DDB_OC1A))))
        return none;                              /* an input: nothing driven */
    if (avr->data[ADDR_PRR] & (1u << PRR_PRTIM1))
        return none;                              /* Timer1 powered down */
    unsigned ps = prescale[tccr1b & 7];
    if (!ps)
        return none;                              /* stopped (or external clock, not modelled) */
    unsigned com = (tccr1a >> (ch ? 4 : 6)) & 3;
    if (!com)
        return none;                              /* normal port operation: PORTB's level */
    unsigned wgm = (unsigned)((tccr1b >> 3) & 3) << 2 | (tccr1a & 3);
    uint32_t ocr = reg16(ch ? ADDR_OCR1BL : ADDR_OCR1AL);
    uint32_t top;
    switch (wgm) {
    case 0: top = 0xFFFF; break;
    case 1: case 5: top = 0xFF; break;
    case 2: case 6: top = 0x1FF; break;
    case 3: case 7: top = 0x3FF; break;
    case 4: case 9: case 11: case 15: top = reg16(ADDR_OCR1AL); break;
    case 8: case 10: case 12: case 14: top = reg16(ADDR_ICR1L); break;
    default: return none;                         /* 13: reserved */
    }
    if (!top)
        return none;
    uint64_t high, period;                        /* in timer ticks */
    if (wgm == 0 || wgm == 4 || wgm == 12) {      /* normal, CTC: only toggle makes a wave */
        if (com != 1 || ocr > top)
            return none;                          /* set/clear on match: a level */
        high = top + 1;
        period = 2 * (uint64_t)(top + 1);
    } else if (wgm == 5 || wgm == 6 || wgm == 7 || wgm == 14 || wgm == 15) {   /* fast PWM */
        if (com == 1) {
            if (ch || wgm < 14)
                return none;                      /* disconnected */
            high = top + 1;                       /* OC1A toggles at TOP */
            period = 2 * (uint64_t)(top + 1);
        } else {
            if (ocr >= top)
                return none;                      /* constant high (or low, inverted) */
            high = com == 2 ? ocr + 1 : top - ocr;
            period = top + 1;
        }
    } else {                                      /* phase correct, phase and frequency correct */
        if (com == 1) {
            if (ch || !(wgm == 9 || wgm == 11))
                return none;                      /* disconnected */
            high = 2 * (uint64_t)top;             /* OC1A toggles once per up-down cycle */
            period = 4 * (uint64_t)top;
        } else {
            if (ocr == 0 || ocr >= top)
                return none;                      /* constant low / high */
            high = com == 2 ? 2 * (uint64_t)ocr : 2 * (uint64_t)(top - ocr);
            period = 2 * (uint64_t)top;
        }
    }
    struct wave w;
    w.high_ns = (long long)(high * ps * 1000000000ULL / avr->frequency);
    w.period_ns = (long long)(period * ps * 1000000000ULL / avr->frequency);
    return w;
}

static uint64_t sim_us(void)
{
    return (uint64_t)avr->cycle * 1000000ULL / avr->frequency;
}

static uint64_t wall_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ULL + (uint64_t)ts.tv_nsec;
}

/* Move bytes between the pty and the queues; wait up to timeout_ms (-1:
 * forever) for something to happen, also on stdin when watch_stdin.
 * Returns poll's revents of stdin (0 when not watched or nothing). */
static int service(int timeout_ms, int watch_stdin)
{
    struct pollfd p[2];
    int n = 0, in_i = -1;
    if (master < 0 && !watch_stdin)
        return 0;   /* --uart-stdio: no pty to serve */
    p[n].fd = master;   /* -1 (no pty): poll ignores it */
    p[n].events = POLLIN | (txq.len ? POLLOUT : 0);
    p[n].revents = 0;
    n++;
    if (watch_stdin) {
        in_i = n;
        p[n].fd = 0;
        p[n].events = POLLIN;
        p[n].revents = 0;
        n++;
    }
    int r = poll(p, (nfds_t)n, timeout_ms);
    if (r < 0) {
        if (errno == EINTR)
            return 0;
        die(1, "poll: %s", strerror(errno));
    }
    if (p[0].revents & POLLIN) {
        uint8_t buf[4096];
        size_t room = QCAP - rxq.len;
        if (room > sizeof(buf))
            room = sizeof(buf);
        if (room) {
            ssize_t k = read(master, buf, room);
            for (ssize_t i = 0; i < k; i++)
                q_push(&rxq, buf[i]);
            if (k > 0)
                rx_total += (uint64_t)k;
        }
    }
    if (p[0].revents & POLLOUT) {
        while (txq.len) {
            size_t chunk = txq.len;
            if (txq.head + chunk > QCAP)
                chunk = QCAP - txq.head;
            ssize_t k = write(master, txq.buf + txq.head, chunk);
            if (k <= 0)
                break;
            txq.head = (txq.head + (size_t)k) % QCAP;
            txq.len -= (size_t)k;
        }
    }
    if ((p[0].revents & POLLHUP) && !(p[0].revents & POLLIN))
        return -1;   /* client closed the pty */
    return in_i >= 0 ? p[in_i].revents : 0;
}

/* Simulate until the cycle counter reaches `until`. */
static void run_until(avr_cycle_count_t until, int paced, uint64_t wall0, avr_cycle_count_t cyc0)
{
    const avr_cycle_count_t chunk = avr->frequency / 1000;   /* 1 ms of simulated time */
    while (avr->cycle < until) {
        avr_cycle_count_t stop = avr->cycle + chunk;
        if (stop > until)
            stop = until;
        while (avr->cycle < stop) {
            int st = avr_run(avr);
            if (st == cpu_Done || st == cpu_Crashed)
                die(3, "AVR stopped (%s) at %llu us, pc 0x%x", st == cpu_Done ? "done" : "crashed",
                    (unsigned long long)sim_us(), avr->pc);
            if (avr->pc == avr->reset_pc) {   /* back at the reset vector (watchdog reset, jump to 0) */
                resets++;
                reset_mcusr = avr->data[ADDR_MCUSR];
            }
            if (avr->pc == 0)
                app_starts++;
        }
        service(0, 0);
        feed_uart();
        if (paced) {
            uint64_t sim_ns = (uint64_t)(avr->cycle - cyc0) * 1000000000ULL / avr->frequency;
            uint64_t w = wall_ns() - wall0;
            if (sim_ns > w) {
                uint64_t d = sim_ns - w;
                struct timespec ts = {(time_t)(d / 1000000000ULL), (long)(d % 1000000000ULL)};
                nanosleep(&ts, NULL);
            }
        }
    }
}

static int hexval(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* One lock-step reply line (see the header); with --uart-stdio the bytes
 * the AVR sent since the last reply follow in hex. */
static void reply_at(void)
{
    struct wave a = oc1_wave(0), b = oc1_wave(1);
    printf("at %llu %llu %u %u %llu %lld %lld %lld %lld %llu %02x", (unsigned long long)sim_us(),
           (unsigned long long)avr->cycle, reg16(ADDR_OCR1AL), reg16(ADDR_OCR1BL),
           (unsigned long long)tx_total, a.high_ns, a.period_ns, b.high_ns, b.period_ns,
           (unsigned long long)resets, reset_mcusr);
    if (master < 0) {
        static const char digits[] = "0123456789abcdef";
        putchar(' ');
        if (!txq.len)
            putchar('-');
        while (txq.len) {
            uint8_t c = txq.buf[txq.head];
            txq.head = (txq.head + 1) % QCAP;
            txq.len--;
            putchar(digits[c >> 4]);
            putchar(digits[c & 15]);
        }
    }
    putchar('\n');
    fflush(stdout);
}

/* Handle one lock-step command line (NUL-terminated, no newline). */
static void lockstep_command(char *line, avr_cycle_count_t limit, int paced, uint64_t wall0,
                             avr_cycle_count_t cyc0)
{
    unsigned long long t_us = 0, want_rx = 0;
    unsigned addr = 0, count = 0;
    if (!strncmp(line, "rx ", 3)) {
        if (master >= 0)
            die(1, "rx: only with --uart-stdio (bytes come from the pty)");
        for (char *p = line + 3; p[0] && p[1]; p += 2) {
            int hi = hexval(p[0]), lo = hexval(p[1]);
            if (hi < 0 || lo < 0)
                die(1, "rx: not hex at offset %ld", (long)(p - line));
            if (!q_push(&rxq, (uint8_t)(hi << 4 | lo)))
                die(1, "rx: %d bytes already wait for the UART", QCAP);
            rx_total++;
        }
        return;
    }
    if (sscanf(line, "peek %i %i", (int *)&addr, (int *)&count) == 2) {
        if (addr + count > (unsigned)avr->ramend + 1 || count > 64)
            die(1, "peek outside the data space: %s", line);
        printf("mem %u", addr);
        for (unsigned k = 0; k < count; k++)
            printf(" %02x", avr->data[addr + k]);
        printf("\n");
        fflush(stdout);
        return;
    }
    if (!strncmp(line, "poke ", 5)) {
        char *p = line + 5, *endp;
        unsigned long a = strtoul(p, &endp, 0);
        unsigned nb = 0;
        uint8_t bytes[8];
        for (p = endp; nb < 8; p = endp) {
            unsigned long v = strtoul(p, &endp, 16);
            if (endp == p)
                break;
            if (v > 0xFF)
                die(1, "poke: byte out of range: %s", line);
            bytes[nb++] = (uint8_t)v;
        }
        if (!nb || a + nb > (unsigned long)avr->ramend + 1)
            die(1, "bad poke: %s", line);
        memcpy(avr->data + a, bytes, nb);
        printf("ok %lu\n", a);
        fflush(stdout);
        return;
    }
    if (sscanf(line, "pc %i", (int *)&addr) == 1) {
        if (addr >= avr->flashend || addr & 1)
            die(1, "pc: not an instruction address in flash: %s", line);
        avr->pc = addr;
        printf("ok pc\n");
        fflush(stdout);
        return;
    }
    if (sscanf(line, "reset %i", (int *)&addr) == 1) {
        avr_reset(avr);
        avr->data[ADDR_MCUSR] = (uint8_t)addr;
        printf("ok reset\n");
        fflush(stdout);
        return;
    }
    if (!strcmp(line, "boots")) {
        printf("boots %llu %llu\n", (unsigned long long)resets, (unsigned long long)app_starts);
        fflush(stdout);
        return;
    }
    if (sscanf(line, "run %llu %llu", &t_us, &want_rx) != 2)
        die(1, "bad command: %.60s", line);
    uint64_t wait0 = wall_ns();
    while (rx_total < want_rx) {
        if (master < 0)
            die(1, "run: %llu bytes announced, %llu came in rx commands", want_rx,
                (unsigned long long)rx_total);
        if (service(100, 0) < 0)
            die(2, "client closed the pty");
        if (wall_ns() - wait0 > 10000000000ULL)
            die(2, "waited 10 s for %llu bytes from the pty, have %llu",
                want_rx, (unsigned long long)rx_total);
    }
    feed_uart();
    avr_cycle_count_t until = (avr_cycle_count_t)t_us * avr->frequency / 1000000ULL;
    if (limit && until > limit)
        until = limit;
    run_until(until, paced, wall0, cyc0);
    reply_at();
}

#define LINE_CAP (1u << 20)   /* an rx line of up to ~512 KB of bytes */

static int lockstep_loop(avr_cycle_count_t limit, int paced, uint64_t wall0, avr_cycle_count_t cyc0)
{
    static char line[LINE_CAP + 1];
    size_t have = 0, scanned = 0;
    for (;;) {
        int rev = service(-1, 1);
        if (rev < 0)
            return 0;
        if (!(rev & (POLLIN | POLLHUP)))
            continue;
        if (have == LINE_CAP)
            die(1, "command line longer than %u bytes", LINE_CAP);
        ssize_t k = read(0, line + have, LINE_CAP - have);
        if (k <= 0)
            return 0;   /* stdin closed */
        have += (size_t)k;
        size_t start = 0;
        for (size_t i = scanned; i < have; i++) {
            if (line[i] != '\n')
                continue;
            line[i] = 0;
            if (!strcmp(line + start, "quit"))
                return 0;
            lockstep_command(line + start, limit, paced, wall0, cyc0);
            start = i + 1;
        }
        memmove(line, line + start, have - start);
        have -= start;
        scanned = have;
    }
}

static void usage(void)
{
    fprintf(stderr,
            "usage: flotsim [options] FIRMWARE.elf\n"
            "  --mcu NAME           AVR part (default atmega328p)\n"
            "  --freq HZ            clock (default 8000000)\n"
            "  --eeprom FILE        load FILE into EEPROM at address 0 before the start\n"
            "  --bootloader HEX     load a bootloader image (Intel hex) into flash too\n"
            "  --hfuse BYTE         high fuse (default 0xDA, the Fio's): BOOTRST programmed makes\n"
            "                       the boot section (BOOTSZ) the reset vector\n"
            "  --mcusr BYTE         MCUSR at the start (the power-on reset's PORF = 0x01; default 0)\n"
            "  --poke-at-pc ADDR    when the CPU first reaches byte address ADDR ...\n"
            "  --poke-u32 ADDR=VAL  ... write the little-endian u32 VAL at data address ADDR\n"
            "                       (e.g. timer0_millis at main, to test millis() wrap-around)\n"
            "  --limit-ms MS        stop at MS of simulated time (0: none; default 0)\n"
            "  --paced              run at wall-clock speed (default: flat out)\n"
            "  --log-ms MS          free-running: print motors every MS of simulated time (default 100)\n"
            "  --lockstep           take run/quit commands on stdin (see the source header)\n"
            "  --uart-stdio         with --lockstep: UART bytes in rx commands and run replies, no pty\n"
            "  --wait-client-ms MS  give up when nobody opens the pty within MS (default 10000)\n");
    exit(1);
}

int main(int argc, char **argv)
{
    const char *mcu = "atmega328p", *elf = NULL, *eeprom = NULL;
    const char *bootloader = NULL;
    unsigned long hfuse = 0xDA, mcusr0 = 0;
    unsigned long freq = 8000000;
    unsigned long long limit_ms = 0, log_ms = 100, wait_ms = 10000;
    long poke_pc = -1, poke_addr = -1;
    unsigned long poke_val = 0;
    int paced = 0, lockstep = 0, uart_stdio = 0;

    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--mcu") && v) mcu = v, i++;
        else if (!strcmp(a, "--freq") && v) freq = strtoul(v, NULL, 0), i++;
        else if (!strcmp(a, "--eeprom") && v) eeprom = v, i++;
        else if (!strcmp(a, "--bootloader") && v) bootloader = v, i++;
        else if (!strcmp(a, "--hfuse") && v) hfuse = strtoul(v, NULL, 0), i++;
        else if (!strcmp(a, "--mcusr") && v) mcusr0 = strtoul(v, NULL, 0), i++;
        else if (!strcmp(a, "--poke-at-pc") && v) poke_pc = strtol(v, NULL, 0), i++;
        else if (!strcmp(a, "--poke-u32") && v) {
            char *eq = strchr(v, '=');
            if (!eq) usage();
            poke_addr = strtol(v, NULL, 0);
            poke_val = strtoul(eq + 1, NULL, 0);
            i++;
        }
        else if (!strcmp(a, "--limit-ms") && v) limit_ms = strtoull(v, NULL, 0), i++;
        else if (!strcmp(a, "--log-ms") && v) log_ms = strtoull(v, NULL, 0), i++;
        else if (!strcmp(a, "--wait-client-ms") && v) wait_ms = strtoull(v, NULL, 0), i++;
        else if (!strcmp(a, "--paced")) paced = 1;
        else if (!strcmp(a, "--lockstep")) lockstep = 1;
        else if (!strcmp(a, "--uart-stdio")) uart_stdio = 1;
        else if (a[0] == '-') usage();
        else elf = a;
    }
    if (!elf || (poke_pc >= 0) != (poke_addr >= 0) || (!lockstep && log_ms == 0)
        || (uart_stdio && !lockstep))
        usage();

    avr_global_logger_set(logger);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof(fw));
    if (elf_read_firmware(elf, &fw) != 0)
        die(1, "%s: cannot read the ELF file", elf);
    snprintf(fw.mmcu, sizeof(fw.mmcu), "%s", mcu);
    fw.frequency = (uint32_t)freq;
    avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr)
        die(1, "unknown AVR part %s", mcu);
    avr_init(avr);
    avr->log = LOG_ERROR;   /* simavr 1.6 warns on every OCR1x write in mode 10 (it does not model it) */
    avr_load_firmware(avr, &fw);
    avr->frequency = (uint32_t)freq;
    avr->sleep = no_sleep;

    if (bootloader) {
        ihex_chunk_p chunks = NULL;
        int nc = read_ihex_chunks(bootloader, &chunks);
        if (nc <= 0)
            die(1, "%s: cannot read the Intel hex file", bootloader);
        /* ATmega328P: BOOTSZ1:0 (high fuse bits 2:1) 11 = 256 words ... 00 = 2048 words */
        uint32_t boot_words = 256u << (3 - ((hfuse >> 1) & 3));
        uint32_t boot_start = (avr->flashend + 1) - 2 * boot_words;
        for (int c = 0; c < nc; c++) {
            if (chunks[c].baseaddr < boot_start || chunks[c].baseaddr + chunks[c].size > avr->flashend + 1)
                die(1, "%s: bytes at 0x%x..0x%x lie outside the boot section 0x%x..0x%x (high fuse 0x%02lx)",
                    bootloader, chunks[c].baseaddr, chunks[c].baseaddr + chunks[c].size - 1,
                    boot_start, avr->flashend, hfuse);
            memcpy(avr->flash + chunks[c].baseaddr, chunks[c].data, chunks[c].size);
        }
        free_ihex_chunks(chunks);
        if (!(hfuse & 1))   /* BOOTRST programmed (0): reset into the boot section */
            avr->reset_pc = boot_start;
        avr->fuse[1] = (uint8_t)hfuse;
        avr->pc = avr->reset_pc;
    }
    avr->data[ADDR_MCUSR] = (uint8_t)mcusr0;

    if (eeprom) {
        static uint8_t ee[4096];
        FILE *f = fopen(eeprom, "rb");
        if (!f)
            die(1, "%s: %s", eeprom, strerror(errno));
        size_t n = fread(ee, 1, sizeof(ee), f);
        fclose(f);
        avr_eeprom_desc_t d = {.ee = ee, .offset = 0, .size = (uint32_t)n};
        /* simavr 1.6 returns -1 from this ioctl on success too: read it back */
        avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d);
        avr_eeprom_desc_t g = {.ee = NULL, .offset = 0, .size = (uint32_t)n};
        avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &g);
        if (!g.ee || memcmp(g.ee, ee, n) != 0)
            die(1, "%s: EEPROM image not loaded (%zu bytes)", eeprom, n);
    }

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    irq_input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            on_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            on_xoff, NULL);

    if (uart_stdio) {
        printf("uart stdio\n");
        fflush(stdout);
    } else {
        /* our own pty, raw; the slave is closed so that POLLHUP on the master
         * tells whether a client holds it open */
        int slave;
        char path[256];
        if (openpty(&master, &slave, path, NULL, NULL) != 0)
            die(1, "openpty: %s", strerror(errno));
        struct termios tio;
        if (tcgetattr(slave, &tio) == 0) {
            cfmakeraw(&tio);
            tcsetattr(slave, TCSANOW, &tio);
        }
        close(slave);
        fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
        printf("pty %s\n", path);
        fflush(stdout);

        uint64_t t0 = wall_ns();
        for (;;) {
            struct pollfd p = {master, POLLIN, 0};
            poll(&p, 1, 10);
            if (!(p.revents & POLLHUP))
                break;
            if (wall_ns() - t0 > wait_ms * 1000000ULL)
                die(2, "nobody opened %s within %llu ms", path, wait_ms);
        }
    }

    if (poke_pc >= 0) {
        avr_cycle_count_t guard = avr->cycle + 10ULL * freq;
        while (avr->pc != (avr_flashaddr_t)poke_pc) {
            int st = avr_run(avr);
            if (st == cpu_Done || st == cpu_Crashed || avr->cycle > guard)
                die(1, "never reached pc 0x%lx", poke_pc);
        }
        for (int k = 0; k < 4; k++)
            avr->data[poke_addr + k] = (uint8_t)(poke_val >> (8 * k));
    }

    const avr_cycle_count_t limit = limit_ms ? (avr_cycle_count_t)limit_ms * freq / 1000 : 0;
    uint64_t wall0 = wall_ns();
    avr_cycle_count_t cyc0 = avr->cycle;

    if (lockstep)
        return lockstep_loop(limit, paced, wall0, cyc0);

    const avr_cycle_count_t log_every = (avr_cycle_count_t)log_ms * freq / 1000;
    avr_cycle_count_t next_log = avr->cycle;
    for (;;) {
        if (avr->cycle >= next_log) {
            printf("motors %llu %u %u icr1 %u pins %lld %lld resets %llu\n",
                   (unsigned long long)sim_us(), reg16(ADDR_OCR1AL), reg16(ADDR_OCR1BL),
                   reg16(ADDR_ICR1L), oc1_wave(0).high_ns, oc1_wave(1).high_ns,
                   (unsigned long long)resets);
            fflush(stdout);
            next_log += log_every;
        }
        if (limit && avr->cycle >= limit) {
            while (txq.len && service(100, 0) >= 0)
                ;
            printf("done %llu\n", (unsigned long long)sim_us());
            return 0;
        }
        avr_cycle_count_t until = next_log;
        if (limit && until > limit)
            until = limit;
        run_until(until, paced, wall0, cyc0);
        if (service(0, 0) < 0) {
            printf("closed %llu\n", (unsigned long long)sim_us());
            return 0;
        }
    }
}
