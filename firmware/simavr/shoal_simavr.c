/* shoal-simavr: runs the fish firmware's ELF on simavr's ATmega328P at 16 MHz,
 * as one emulated Arduino Nano, for the tests and `shoal sim --firmware`.
 *
 *   shoal-simavr [options] build/shoal_fish.elf
 *     --fish N --key HEX64   write an id + key provisioning block into the
 *                            EEPROM before boot (else the compiled-in key)
 *     --key-env VAR          the same key, from environment variable VAR:
 *                            argv is world-readable (ps, /proc/PID/cmdline),
 *                            a process's environment is not
 *     --eeprom FILE          load the EEPROM from FILE (if it exists) and save
 *                            it back at exit: a fish that keeps its boot
 *                            counter and replay window across runs
 *     --battery-mv MV        battery voltage (default 8200 mV; A0 sees half)
 *     --link PATH            also make PATH a symlink to the PTY
 *     --seconds S            stop after S emulated seconds (default: run on)
 *     --fast                 do not pace to real time (benchmarks, tests)
 *     --spans                print every measured span (see below)
 *     --profile              at exit, instructions executed per flash address
 *     --periods              a line at every 20 ms servo period (below)
 *
 * The UART is a PTY (9600 baud timing is simavr's). stdout, one line each,
 * flushed (t = emulated CPU cycles since power-up, 16 per microsecond):
 *   pty <path>                       first line: open this as the fish's radio
 *   servo_us <t> <pulse_us>          Timer1's OCR1A was written with a new value
 *                                    (pulse in us, 0.5 us steps; it takes effect
 *                                    at the start of the next 20 ms period)
 *   period <t> <pulse_us>            with --periods: a servo period starts (Timer1
 *                                    overflow); this pulse is the one output
 *                                    during it (OCR1A is double-buffered)
 *   stack <t> <used_bytes> <free_bytes> <pc>  the stack's high water grew
 *                                    (bytes below RAMEND; free above
 *                                    .data+.bss; pc where it was reached);
 *                                    checked every instruction, printed at
 *                                    most once an emulated second and at exit
 *   span <name> <t> <cycles>         with --spans: a marked span ended
 *   load <t> <busy_pct_last_s> <worst_period_busy_pct> <n_periods_over_50pct>
 *                                    each emulated second: CPU busy (not
 *                                    sleeping) in the last second, in the
 *                                    busiest 20 ms servo period so far (Timer1
 *                                    overflow to overflow), and how many periods
 *                                    so far were over half busy
 *   stat <name> <count> <min> <mean> <max>   at exit, cycles per span
 *   window <t_start> <busy_pct>      with --spans: a new busiest servo period
 *   profile <addr> <count>           with --profile, at exit
 *   exit <t> <reason>                last line
 * stdin (optional), one command a line: "battery <mV>", "reset", "quit".
 *
 * simavr's own log lines go to stderr. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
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
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_cycle_timers.h>
#include <avr_uart.h>
#include <avr_adc.h>
#include <avr_eeprom.h>

#include "../src/persist.h"
#include "../src/port.h"

#define F_HZ 16000000ull
#define RAMEND 0x08FF
#define GPIOR0_ADDR 0x3E
#define OCR1AL_ADDR 0x88
#define OCR1AH_ADDR 0x89
#define EEPROM_SIZE 1024

static avr_t *avr;
static int pty_master = -1, pty_slave = -1;
static avr_irq_t *uart_in;
static avr_irq_t *adc0;
static int uart_xoff;
static volatile sig_atomic_t stop_signal;
static int reset_requested;
static int fast, print_spans, profile, print_periods;
static unsigned long long *pc_hist; /* --profile: instructions executed per flash word */
static uint32_t battery_mv = 8200;
static unsigned long long stop_at;
static struct timespec wall0;
static unsigned static_end; /* first address above .data + .bss */
static unsigned long long stack_min_sp = RAMEND;
static unsigned stack_min_pc; /* where it was reached, flash byte address */

static void out(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vprintf(fmt, ap);
    va_end(ap);
    fputc('\n', stdout);
    fflush(stdout);
}

/* Timer1 overflow vector (13) at flash byte 0x34: its entry is the start of
 * a servo period. */
#define TIMER1_OVF_VECTOR_PC 0x34

/* ---- spans marked by the firmware (GPIOR0 writes, port.h) ---- */
struct span {
    const char *name;
    uint8_t begin, end;
    unsigned long long started;
    unsigned long long count, sum, min, max;
    int open;
};
static struct span spans[] = {
    {"verify", SHOAL_MARK_VERIFY_BEGIN, SHOAL_MARK_VERIFY_END, 0, 0, 0, ~0ull, 0, 0},
    {"rx_frame", SHOAL_MARK_OPEN_BEGIN, SHOAL_MARK_OPEN_END, 0, 0, 0, ~0ull, 0, 0},
    {"seal", SHOAL_MARK_SEAL_BEGIN, SHOAL_MARK_SEAL_END, 0, 0, 0, ~0ull, 0, 0},
    {"tick", SHOAL_MARK_TICK_BEGIN, SHOAL_MARK_TICK_END, 0, 0, 0, ~0ull, 0, 0},
    {"awake", SHOAL_MARK_AWAKE, SHOAL_MARK_SLEEP, 0, 0, 0, ~0ull, 0, 0},
};
#define NSPANS (sizeof spans / sizeof spans[0])

static void on_mark(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)param;
    a->data[addr] = v;
    for (unsigned i = 0; i < NSPANS; i++) {
        struct span *s = &spans[i];
        if (v == s->begin) {
            /* The loop may pass again without sleeping: the awake span runs
             * from the first wake-up to the sleep. */
            if (s->open && s->begin == SHOAL_MARK_AWAKE)
                continue;
            s->started = a->cycle;
            s->open = 1;
        } else if (v == s->end && s->open) {
            unsigned long long d = a->cycle - s->started;
            s->open = 0;
            s->count++;
            s->sum += d;
            if (d < s->min)
                s->min = d;
            if (d > s->max)
                s->max = d;
            if (print_spans)
                out("span %s %llu %llu", s->name, (unsigned long long)a->cycle, d);
        }
    }
}

/* ---- servo: OCR1A writes (the high byte is written first, then the low) ---- */
static int last_ocr = -1;
static void on_ocr1al(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)addr;
    (void)param;
    int ocr = v | (a->data[OCR1AH_ADDR] << 8);
    if (ocr != last_ocr) {
        last_ocr = ocr;
        if (ocr & 1)
            out("servo_us %llu %d.5", (unsigned long long)a->cycle, ocr / 2);
        else
            out("servo_us %llu %d", (unsigned long long)a->cycle, ocr / 2);
    }
}

/* ---- UART <-> PTY ---- */
static unsigned long long tx_dropped;
static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    uint8_t b = (uint8_t)value;
    /* No client, or a client not reading: the byte is lost, as on the air. */
    if (write(pty_master, &b, 1) != 1)
        tx_dropped++;
}
static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)param;
    if (value)
        uart_xoff = 0;
}
static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)param;
    if (value)
        uart_xoff = 1;
}

static void pump_pty(void)
{
    /* Feed at most what simavr's UART FIFO takes; it delivers them to the
     * AVR at the baud rate. */
    for (int i = 0; i < 16 && !uart_xoff; i++) {
        uint8_t b;
        ssize_t n = read(pty_master, &b, 1);
        if (n != 1)
            break;
        avr_raise_irq(uart_in, b);
    }
}

/* ---- stdin control ---- */
static void poll_stdin(void)
{
    static char line[128];
    static size_t len;
    static int eof;
    if (eof)
        return;
    struct pollfd p = {0, POLLIN, 0};
    while (poll(&p, 1, 0) > 0 && (p.revents & (POLLIN | POLLHUP))) {
        char c;
        ssize_t n = read(0, &c, 1);
        if (n <= 0) {
            eof = 1; /* no controller: run on */
            return;
        }
        if (c != '\n') {
            if (len < sizeof line - 1)
                line[len++] = c;
            continue;
        }
        line[len] = 0;
        len = 0;
        unsigned mv;
        if (sscanf(line, "battery %u", &mv) == 1) {
            battery_mv = mv;
            avr_raise_irq(adc0, battery_mv / 2);
        } else if (!strcmp(line, "reset")) {
            reset_requested = 1; /* not from inside a cycle timer: see main() */
        } else if (!strcmp(line, "quit")) {
            stop_signal = 1;
        } else {
            fprintf(stderr, "shoal-simavr: unknown command: %s\n", line);
        }
    }
}

static void no_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    (void)how_long;
}

/* The deepest the stack has been: bytes below RAMEND, and what was left
 * between it and the static data (.data + .bss). Printed when it grew. */
static void report_stack(void)
{
    static unsigned long long reported = RAMEND;
    if (stack_min_sp < reported) {
        reported = stack_min_sp;
        out("stack %llu %u %d 0x%04x", (unsigned long long)avr->cycle, (unsigned)(RAMEND - stack_min_sp),
            (int)stack_min_sp - (int)static_end + 1, stack_min_pc);
    }
}

static void on_signal(int s)
{
    (void)s;
    stop_signal = 1;
}

/* ---- 1 ms housekeeping: PTY, stdin, real-time pacing, load ---- */
static unsigned long long idle_cycles, window_idle, second_idle;
static unsigned long long window_start, second_start;
static double worst_window_busy;
static unsigned long long windows_over_half, windows_total;

static avr_cycle_count_t every_ms(struct avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)param;
    pump_pty();
    poll_stdin();
    if (!fast) {
        struct timespec now;
        clock_gettime(CLOCK_MONOTONIC, &now);
        double wall = (double)(now.tv_sec - wall0.tv_sec) + (now.tv_nsec - wall0.tv_nsec) * 1e-9;
        double emu = (double)a->cycle / F_HZ;
        if (emu > wall + 0.0005) {
            struct timespec d = {0, (long)((emu - wall) * 1e9)};
            nanosleep(&d, NULL);
        }
    }
    return when + F_HZ / 1000;
}

int main(int argc, char **argv)
{
    const char *elf = NULL, *eeprom_file = NULL, *link_path = NULL, *key_hex = NULL;
    int fish = 0;
    double seconds = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--fish") && v) { fish = atoi(v); i++; }
        else if (!strcmp(a, "--key") && v) { key_hex = v; i++; }
        else if (!strcmp(a, "--key-env") && v) {
            key_hex = getenv(v);
            if (!key_hex) {
                fprintf(stderr, "%s: --key-env %s: no such environment variable\n", argv[0], v);
                return 2;
            }
            i++;
        }
        else if (!strcmp(a, "--eeprom") && v) { eeprom_file = v; i++; }
        else if (!strcmp(a, "--battery-mv") && v) { battery_mv = (uint32_t)atoi(v); i++; }
        else if (!strcmp(a, "--link") && v) { link_path = v; i++; }
        else if (!strcmp(a, "--seconds") && v) { seconds = atof(v); i++; }
        else if (!strcmp(a, "--fast")) fast = 1;
        else if (!strcmp(a, "--spans")) print_spans = 1;
        else if (!strcmp(a, "--profile")) profile = 1;
        else if (!strcmp(a, "--periods")) print_periods = 1;
        else if (a[0] != '-' && !elf) elf = a;
        else {
            fprintf(stderr, "usage: %s [--fish N --key HEX64] [--eeprom FILE] [--battery-mv MV] "
                            "[--key-env VAR] [--link PATH] [--seconds S] [--fast] [--spans] firmware.elf\n", argv[0]);
            return 2;
        }
    }
    if (!elf) {
        fprintf(stderr, "%s: no firmware ELF given\n", argv[0]);
        return 2;
    }
    uint8_t key[32];
    if ((fish != 0) != (key_hex != NULL)) {
        fprintf(stderr, "%s: --fish and --key go together\n", argv[0]);
        return 2;
    }
    if (key_hex) {
        if (strlen(key_hex) != 64 || fish < 1 || fish > 250) {
            fprintf(stderr, "%s: --key needs 64 hex digits and --fish 1..250\n", argv[0]);
            return 2;
        }
        for (int i = 0; i < 32; i++) {
            unsigned x;
            if (sscanf(key_hex + 2 * i, "%2x", &x) != 1) {
                fprintf(stderr, "%s: --key is not hex\n", argv[0]);
                return 2;
            }
            key[i] = (uint8_t)x;
        }
    }

    /* simavr reports what it loads on stdout; keep stdout for the protocol. */
    fflush(stdout);
    int saved_stdout = dup(1);
    dup2(2, 1);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "%s: cannot read %s\n", argv[0], elf);
        return 1;
    }
    strcpy(fw.mmcu, "atmega328p");
    fw.frequency = F_HZ;
    avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr) {
        fprintf(stderr, "%s: simavr has no atmega328p\n", argv[0]);
        return 1;
    }
    avr_init(avr);
    avr->vcc = avr->avcc = avr->aref = 5000;
    avr_load_firmware(avr, &fw);
    fflush(stdout);
    dup2(saved_stdout, 1);
    close(saved_stdout);
    /* Sleep costs no wall time here: every_ms() paces the run instead. */
    avr->sleep = no_sleep;
    static_end = 0x100 + fw.datasize + fw.bsssize;

    /* EEPROM: a file, then the provisioning block on top. */
    uint8_t ee[EEPROM_SIZE];
    memset(ee, 0xFF, sizeof ee);
    if (eeprom_file) {
        FILE *f = fopen(eeprom_file, "rb");
        if (f) {
            size_t n = fread(ee, 1, sizeof ee, f);
            (void)n;
            fclose(f);
        }
    }
    if (key_hex)
        prov_encode((uint8_t)fish, key, ee + PROV_ADDR);
    avr_eeprom_desc_t d = {ee, 0, EEPROM_SIZE};
    avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d);

    /* The PTY: raw, non-blocking on our side. */
    char name[128];
    if (openpty(&pty_master, &pty_slave, name, NULL, NULL) != 0) {
        perror("openpty");
        return 1;
    }
    struct termios t;
    tcgetattr(pty_slave, &t);
    cfmakeraw(&t);
    cfsetispeed(&t, B9600);
    cfsetospeed(&t, B9600);
    tcsetattr(pty_slave, TCSANOW, &t);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    if (link_path) {
        unlink(link_path);
        if (symlink(name, link_path) != 0)
            fprintf(stderr, "shoal-simavr: cannot link %s: %s\n", link_path, strerror(errno));
    }
    out("pty %s", name);

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_xoff, NULL);
    adc0 = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
    avr_raise_irq(adc0, battery_mv / 2);
    avr_register_io_write(avr, GPIOR0_ADDR, on_mark, NULL);
    avr_register_io_write(avr, OCR1AL_ADDR, on_ocr1al, NULL);
    avr_cycle_timer_register(avr, F_HZ / 1000, every_ms, NULL);

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    if (profile)
        pc_hist = calloc(0x4000, sizeof *pc_hist);
    stop_at = seconds > 0 ? (unsigned long long)(seconds * F_HZ) : 0;
    clock_gettime(CLOCK_MONOTONIC, &wall0);
    const char *reason = "signal";
    unsigned long long next_second = F_HZ;
    for (;;) {
        if (stop_signal)
            break;
        if (reset_requested) {
            /* A power cycle: registers and peripherals reset (simavr drops
             * its cycle timers too, so ours is set again); EEPROM and the
             * emulated clock run on. */
            reset_requested = 0;
            avr_reset(avr);
            avr_cycle_timer_register(avr, F_HZ / 1000, every_ms, NULL);
            avr_raise_irq(adc0, battery_mv / 2);
            uart_xoff = 0;
        }
        int sleeping = avr->state == cpu_Sleeping;
        unsigned long long c0 = avr->cycle;
        int state = avr_run(avr);
        /* simavr executes SLEEP and jumps the clock to the next event in the
         * same call: that jump is idle too (less the instruction's cycle). */
        if (sleeping || avr->state == cpu_Sleeping) {
            unsigned long long dc = avr->cycle - c0;
            if (!sleeping && dc > 0)
                dc -= 1;
            idle_cycles += dc;
            window_idle += dc;
            second_idle += dc;
        } else {
            if (pc_hist && c0 < (1ull << 40))
                pc_hist[(avr->pc >> 1) & 0x3FFF]++;
            unsigned sp = avr->data[R_SPL] | (avr->data[R_SPH] << 8);
            if (sp < stack_min_sp && sp >= 0x100) {
                stack_min_sp = sp;
                stack_min_pc = avr->pc;
            }
        }
        if (state == cpu_Done || state == cpu_Crashed) {
            reason = state == cpu_Done ? "done" : "crashed";
            break;
        }
        /* Servo periods: from one Timer1 overflow to the next, the busy share
         * of each. */
        if (avr->pc == TIMER1_OVF_VECTOR_PC && avr->cycle != window_start && print_periods) {
            /* The overflow is at TOP; at BOTTOM, a timer clock later, the
             * double-buffered OCR1A takes the value written before now. */
            int ocr = avr->data[OCR1AL_ADDR] | (avr->data[OCR1AH_ADDR] << 8);
            if (ocr & 1)
                out("period %llu %d.5", (unsigned long long)avr->cycle, ocr / 2);
            else
                out("period %llu %d", (unsigned long long)avr->cycle, ocr / 2);
        }
        if (avr->pc == TIMER1_OVF_VECTOR_PC && avr->cycle != window_start) {
            unsigned long long len = avr->cycle - window_start;
            if (window_start && len > 0 && len < F_HZ) {
                double busy = 100.0 * (double)(len - window_idle) / (double)len;
                if (busy > worst_window_busy) {
                    worst_window_busy = busy;
                    if (print_spans)
                        out("window %llu %.2f", window_start, busy);
                }
                windows_total++;
                if (busy > 50.0)
                    windows_over_half++;
            }
            window_start = avr->cycle;
            window_idle = 0;
        }
        if (avr->cycle >= next_second) {
            unsigned long long len = avr->cycle - second_start;
            report_stack();
            out("load %llu %.2f %.2f %llu", (unsigned long long)avr->cycle,
                100.0 * (double)(len - second_idle) / (double)len, worst_window_busy,
                windows_over_half);
            second_start = avr->cycle;
            second_idle = 0;
            next_second += F_HZ;
        }
        if (stop_at && avr->cycle >= stop_at) {
            reason = "time";
            break;
        }
    }
    report_stack();
    if (pc_hist) {
        /* every executed flash word: "profile <byte address> <instructions>" */
        for (unsigned w = 0; w < 0x4000; w++)
            if (pc_hist[w])
                out("profile 0x%04x %llu", w * 2, pc_hist[w]);
    }
    for (unsigned i = 0; i < NSPANS; i++) {
        struct span *s = &spans[i];
        out("stat %s %llu %llu %llu %llu", s->name, s->count, s->count ? s->min : 0,
            s->count ? s->sum / s->count : 0, s->max);
    }
    if (eeprom_file) {
        avr_eeprom_desc_t g = {ee, 0, EEPROM_SIZE};
        avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &g);
        FILE *f = fopen(eeprom_file, "wb");
        if (f) {
            fwrite(ee, 1, EEPROM_SIZE, f);
            fclose(f);
        } else {
            fprintf(stderr, "shoal-simavr: cannot save %s: %s\n", eeprom_file, strerror(errno));
        }
    }
    if (link_path)
        unlink(link_path);
    out("exit %llu %s", (unsigned long long)avr->cycle, reason);
    return 0;
}
