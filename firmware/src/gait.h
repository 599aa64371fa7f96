/* The gait generator: the C twin of twin/src/gait.rs, equal to it sample for
 * sample at the radio's 0.1 deg (proved by twin/tests/firmware_gait.rs).
 *
 * No floating point: AVR `double` is a 32-bit float, whose 24-bit mantissa
 * cannot follow a phase that accumulates for hours. Instead
 *  - phase is exact: a swim's phase is (centihz * k) mod 5000 (k ticks of 20 ms,
 *    f t = centihz k / 5000 cycles), a turn's is (20 k) mod cycle_ms, both kept
 *    as integers advanced once per tick, so they never drift;
 *  - angles are int32 in units of 2^-21 decidegree (4.8e-8 deg), products in
 *    int64, sine and cosine by range reduction to an octant and a Taylor
 *    polynomial in Q31 (error < 1e-11), the smoothstep cross-fade as the exact
 *    rational j^2 (3B - 2j) / B^3.
 * The result is within a few 1e-6 of a decidegree of the f64 Rust, so the
 * quantised samples are identical except when the true angle lies within that
 * of a rounding boundary (x.x5 deg); the test counts those ties. Being integer
 * C, it computes the very same bits on the AVR and on a host. */
#ifndef SHOAL_GAIT_H
#define SHOAL_GAIT_H
#include <stdint.h>
#include "port.h"
SHOAL_EXTERN_C_BEGIN

#define GAIT_STOP 0u
#define GAIT_SWIM 1u
#define GAIT_TURN 2u
#define GAIT_SERVO 3u

/* Fixed-point angle: 2^-21 decidegree. */
#define GAIT_Q 21
typedef int32_t gait_angle;

/* Cross-fades: round(0.3 s / 20 ms) for a new gait, round(0.5 s / 20 ms) for
 * the failsafe (gait.rs DEFAULT_BLEND_S, firmware.rs failsafe_ramp_s). */
#define GAIT_BLEND_TICKS 15u
#define GAIT_FAILSAFE_BLEND_TICKS 25u

/* Limits, in the radio's integer units (gait.rs Gait::validate). */
#define GAIT_MAX_CENTIHZ 350u       /* 3.5 Hz */
#define GAIT_MAX_PHI_DD 800u        /* 80 deg: amplitude, |bias| + amplitude, beat angle */
#define GAIT_MIN_BEAT_MS 40u
#define GAIT_MAX_BEAT_MS 2000u
#define GAIT_MIN_RESTORE_MS 40u
#define GAIT_MAX_RESTORE_MS 5000u
#define GAIT_MAX_SERVO_DD 398       /* floor(10 * alpha(80 deg)) / 10 = 39.8 deg */

typedef struct {
    uint8_t kind;
    uint8_t right;          /* turn: 0 left (positive Phi), 1 right */
    uint16_t centihz;       /* swim */
    uint16_t amp_dd;        /* swim: amplitude; turn: beat angle (0.1 deg) */
    int16_t bias_dd;        /* swim */
    uint16_t beat_ms;       /* turn */
    uint16_t restore_ms;    /* turn */
    gait_angle servo;       /* servo hold, 2^-21 decidegree */
} gait_t;

typedef struct {
    gait_t g;
    uint16_t phase; /* swim: centihz*k mod 5000; turn: 20*k mod cycle_ms */
} gait_segment;

typedef struct {
    gait_segment cur;
    gait_segment prev;   /* being faded out while has_prev && since < blend */
    uint8_t has_prev;
    uint8_t blend;       /* blend length in ticks */
    uint8_t since;       /* ticks since cur started, saturating at 255 */
    gait_angle last;     /* last raw output, where an interrupted blend starts */
    uint32_t tick;       /* index of the next sample (wraps after 2.7 years) */
} gait_gen;

/* Wire values to a gait. Return 0 if accepted, 1 if out of range (never
 * clamped). Integer forms of gait.rs's checks; see gait.c for the one place
 * the f64 original differs at the boundary. */
uint8_t gait_make_swim(gait_t *g, uint16_t centihz, uint16_t amp_dd, int16_t bias_dd);
uint8_t gait_make_turn(gait_t *g, uint8_t right, uint16_t beat_dd, uint16_t beat_ms, uint16_t restore_ms);
uint8_t gait_make_servo(gait_t *g, int16_t servo_dd);
void gait_make_stop(gait_t *g);

void gait_init(gait_gen *gen);
/* Switch (from the next sample on) with a cross-fade of `blend_ticks`. */
void gait_set(gait_gen *gen, const gait_t *g, uint8_t blend_ticks);
/* The next sample, in decidegrees of servo angle, and advance one tick. */
int16_t gait_next(gait_gen *gen);
/* The raw (unquantised) value of the last sample, 2^-21 decidegree. */
gait_angle gait_last_raw(const gait_gen *gen);
uint8_t gait_is_blending(const gait_gen *gen);

/* Exposed for tests: sin(2 pi num/den + quarter_turns pi/2) in Q30, and eq. (4). */
int32_t gait_trig_q30(uint32_t num, uint32_t den, uint8_t quarter_turns);
gait_angle gait_servo_from_phi(gait_angle phi);

SHOAL_EXTERN_C_END
#endif
