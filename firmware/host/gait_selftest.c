/* The gait generator's arithmetic on the AVR equals the host's: one program,
 * built for both, runs the same pseudo-random command sequence (every gait
 * kind, blends interrupted, the failsafe blend) and folds every sample into a
 * CRC-16 chain and a sum. On the host it prints them; on the AVR it stores
 * them in EEPROM bytes 0-7 for the simavr runner's --eeprom file.
 * make -C firmware gait-selftest compares the two. */
#include <stdint.h>

#include "../src/crc16.h"
#include "../src/gait.h"

#define TICKS 30000ul

static uint32_t rng = 0x5eed1234u;
static uint32_t next(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return rng;
}
static int32_t range(int32_t lo, int32_t hi) { return lo + (int32_t)(next() % (uint32_t)(hi - lo + 1)); }

static void run(uint16_t *crc_out, uint32_t *sum_out, uint32_t *n_out)
{
    gait_gen g;
    gait_init(&g);
    uint16_t crc = CRC16_INIT;
    uint32_t sum = 0, n = 0;
    uint32_t next_cmd = 3;
    for (uint32_t t = 0; t < TICKS; t++) {
        if (t == next_cmd) {
            gait_t c;
            uint8_t blend = GAIT_BLEND_TICKS;
            switch (range(0, 5)) {
            case 0: case 1: {
                int32_t amp = range(0, 800);
                gait_make_swim(&c, (uint16_t)range(0, 350), (uint16_t)amp, (int16_t)range(-(800 - amp), 800 - amp));
                break;
            }
            case 2: case 3:
                gait_make_turn(&c, (uint8_t)range(0, 1), (uint16_t)range(0, 800), (uint16_t)range(40, 2000),
                               (uint16_t)range(40, 5000));
                break;
            case 4:
                gait_make_servo(&c, (int16_t)range(-398, 398));
                break;
            default:
                gait_make_stop(&c);
                blend = range(0, 1) ? GAIT_FAILSAFE_BLEND_TICKS : GAIT_BLEND_TICKS;
                break;
            }
            gait_set(&g, &c, blend);
            next_cmd = t + (uint32_t)(range(0, 2) == 0 ? range(1, 14) : range(15, 400));
        }
        int16_t s = gait_next(&g);
        crc = crc16_update(crc16_update(crc, (uint8_t)s), (uint8_t)((uint16_t)s >> 8));
        sum += (uint32_t)(int32_t)s * (t + 1);
        n++;
    }
    *crc_out = crc;
    *sum_out = sum;
    *n_out = n;
}

#ifdef __AVR__
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>
int main(void)
{
    uint16_t crc;
    uint32_t sum, n;
    run(&crc, &sum, &n);
    uint8_t out[10] = {(uint8_t)crc, (uint8_t)(crc >> 8), (uint8_t)sum, (uint8_t)(sum >> 8), (uint8_t)(sum >> 16),
                       (uint8_t)(sum >> 24), (uint8_t)n, (uint8_t)(n >> 8), (uint8_t)(n >> 16), (uint8_t)(n >> 24)};
    eeprom_update_block(out, (void *)0, sizeof out);
    cli();
    sleep_cpu(); /* simavr: "done" */
    for (;;)
        ;
}
#else
#include <stdio.h>
int main(void)
{
    uint16_t crc;
    uint32_t sum, n;
    run(&crc, &sum, &n);
    printf("%04x %08lx %lu\n", crc, (unsigned long)sum, (unsigned long)n);
    return 0;
}
#endif
