/* Gait equality harness: runs firmware/src/gait.c (the very file the AVR
 * build compiles) on a command script read from stdin and prints every 50 Hz
 * sample, for twin/tests/firmware_gait.rs to compare with twin/src/gait.rs.
 *
 * Input, one command per line (# starts a comment), radio integer units:
 *   at <tick> swim <centihz> <amplitude_dd> <bias_dd>
 *   at <tick> turn <0 left|1 right> <beat_dd> <beat_ms> <restore_ms>
 *   at <tick> servo <servo_dd>
 *   at <tick> stop                 (0.3 s cross-fade, as a command)
 *   at <tick> failsafe             (stop with the failsafe's 0.5 s cross-fade)
 *   run <ticks>                    (produce samples up to, not including, <ticks>)
 *   check swim|turn|servo <args>   (print "valid" or "refused": the range checks)
 * Commands must come in tick order; a command at tick N applies from sample N.
 * Output: one line per sample, "<tick> <servo_dd> <raw>", raw being the
 * unquantised value in 2^-21 decidegree, so the test can tell a tie at a
 * rounding boundary from a real difference. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../src/gait.h"

struct pending {
    unsigned long tick;
    gait_t g;
    unsigned blend;
};

static gait_gen gen;

static void run_to(unsigned long end)
{
    while (gen.tick < end) {
        unsigned long t = gen.tick;
        int16_t dd = gait_next(&gen);
        printf("%lu %d %ld\n", t, dd, (long)gait_last_raw(&gen));
    }
}

static int parse(char *kind, char *rest, gait_t *g, unsigned *blend)
{
    long a = 0, b = 0, c = 0, d = 0;
    int n = sscanf(rest, "%ld %ld %ld %ld", &a, &b, &c, &d);
    *blend = GAIT_BLEND_TICKS;
    if (!strcmp(kind, "swim") && n == 3)
        return gait_make_swim(g, (uint16_t)a, (uint16_t)b, (int16_t)c) ? 1 : 0;
    if (!strcmp(kind, "turn") && n == 4)
        return gait_make_turn(g, (uint8_t)a, (uint16_t)b, (uint16_t)c, (uint16_t)d) ? 1 : 0;
    if (!strcmp(kind, "servo") && n == 1)
        return gait_make_servo(g, (int16_t)a) ? 1 : 0;
    if (!strcmp(kind, "stop")) {
        gait_make_stop(g);
        return 0;
    }
    if (!strcmp(kind, "failsafe")) {
        gait_make_stop(g);
        *blend = GAIT_FAILSAFE_BLEND_TICKS;
        return 0;
    }
    return -1;
}

int main(void)
{
    char line[256];
    unsigned long lineno = 0;
    gait_init(&gen);
    while (fgets(line, sizeof line, stdin)) {
        lineno++;
        char *hash = strchr(line, '#');
        if (hash)
            *hash = 0;
        char word[16], kind[16];
        unsigned long tick;
        int off = 0;
        if (sscanf(line, "%15s", word) != 1)
            continue;
        if (!strcmp(word, "run") && sscanf(line, "run %lu", &tick) == 1) {
            run_to(tick);
        } else if (!strcmp(word, "at") &&
                   sscanf(line, "at %lu %15s %n", &tick, kind, &off) == 2) {
            gait_t g;
            unsigned blend;
            if (tick < gen.tick) {
                fprintf(stderr, "line %lu: tick %lu is in the past\n", lineno, tick);
                return 2;
            }
            run_to(tick);
            int r = parse(kind, line + off, &g, &blend);
            if (r < 0) {
                fprintf(stderr, "line %lu: bad command\n", lineno);
                return 2;
            }
            if (r > 0) {
                fprintf(stderr, "line %lu: out of range\n", lineno);
                return 3;
            }
            gait_set(&gen, &g, (uint8_t)blend);
        } else if (!strcmp(word, "check") && sscanf(line, "check %15s %n", kind, &off) == 1) {
            gait_t g;
            unsigned blend;
            int r = parse(kind, line + off, &g, &blend);
            printf("%s\n", r == 0 ? "valid" : r > 0 ? "refused" : "bad");
        } else {
            fprintf(stderr, "line %lu: cannot read: %s", lineno, line);
            return 2;
        }
    }
    fflush(stdout);
    return 0;
}
