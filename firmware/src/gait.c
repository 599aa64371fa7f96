#include "gait.h"

/* ---- fixed-point trigonometry ------------------------------------------ */

#define Q31_ONE 0x80000000u
/* round(pi/4 * 2^32) */
#define PI4_Q32 3373259426u

/* round(2^31 / d): Horner's divisors of the Taylor series, multiplied rather
 * than divided (a 32-bit division costs ~600 cycles on the AVR). */
static const uint32_t SIN_R[5] SHOAL_FLASH = {
    19522579u /* 110 */, 29826162u /* 72 */, 51130563u /* 42 */, 107374182u /* 20 */,
    357913941u /* 6 */,
};
static const uint32_t COS_R[6] SHOAL_FLASH = {
    16268816u /* 132 */, 23860929u /* 90 */, 38347922u /* 56 */, 71582788u /* 30 */,
    178956971u /* 12 */, 1073741824u /* 2 */,
};

/* a * b for Q31 operands in [0, 1], rounded. */
static uint32_t mulq31(uint32_t a, uint32_t b)
{
    return (uint32_t)(((uint64_t)a * b + (UINT64_C(1) << 30)) >> 31);
}

/* 1 - s/d1 (1 - s/d2 (...)): with s = u^2 this is sin(u)/u (5 terms, to u^11)
 * or cos(u) (6 terms, to u^12). For |u| <= pi/4 the first dropped term is below
 * 7e-12, under the Q31 resolution. */
static uint32_t horner(uint32_t s, const uint32_t *r, uint8_t n)
{
    uint32_t t = Q31_ONE;
    for (uint8_t i = 0; i < n; i++)
        t = Q31_ONE - mulq31(mulq31(s, t), SHOAL_FLASH_U32(&r[i]));
    return t;
}

int32_t gait_trig_q30(uint32_t num, uint32_t den, uint8_t quarter_turns)
{
    /* Octant of 2 pi num/den, exactly, in integers; u is the angle into it
     * (mirrored in odd octants so that u stays in [0, pi/4]). */
    uint32_t q = num * 8u; /* num < den <= 10000 */
    uint8_t oct = (uint8_t)(q / den);
    uint32_t rem = q - (uint32_t)oct * den;
    oct = (uint8_t)((oct + 2u * quarter_turns) & 7u);
    uint32_t r = (oct & 1u) ? den - rem : rem;
    uint32_t u = (uint32_t)(((uint64_t)r * PI4_Q32 + den) / (2u * (uint64_t)den));
    uint32_t s = mulq31(u, u);
    uint32_t v;
    if ((oct + 1u) & 2u) /* octants 1, 2, 5, 6: the cosine of u */
        v = horner(s, COS_R, 6);
    else
        v = mulq31(u, horner(s, SIN_R, 5));
    int32_t q30 = (int32_t)((v + 1u) >> 1);
    return oct >= 4 ? -q30 : q30;
}

/* Eq. (4) of the paper, twin/src/reel.rs, for the prototype's geometry
 * (N = 5 vertebrae, wire spacing d = reel radius r = 24 mm):
 *   alpha = (180/pi) (N d / r) sin(Phi / 2N) = (900/pi) deg * sin(Phi / 10)
 * In decidegrees: alpha_dd = (9000/pi) sin(Phi_dd * pi / 18000).
 *   X_C  = round(2^42 pi / 18000): Phi (2^-21 dd) to radians in Q31, >> 32;
 *   A_C  = round(2^20 9000 / pi):  sin in Q31 to alpha (2^-21 dd), >> 30.
 * |Phi| <= 80 deg keeps the argument below 0.14 rad: sin to x^9 is exact to
 * 1e-17 there. Another fish geometry changes these two constants only. */
#define X_C 767603923u
#define A_C 3003948965u

gait_angle gait_servo_from_phi(gait_angle phi)
{
    uint8_t neg = phi < 0;
    uint32_t mag = (uint32_t)(neg ? -(int64_t)phi : phi);
    uint32_t x = (uint32_t)(((uint64_t)mag * X_C + (1ull << 31)) >> 32);
    uint32_t s = mulq31(x, x);
    uint32_t t = Q31_ONE;
    for (uint8_t i = 1; i < 5; i++) /* divisors 72, 42, 20, 6 */
        t = Q31_ONE - mulq31(mulq31(s, t), SHOAL_FLASH_U32(&SIN_R[i]));
    uint32_t sinx = mulq31(x, t);
    int32_t a = (int32_t)(((uint64_t)sinx * A_C + (UINT64_C(1) << 29)) >> 30);
    return neg ? -a : a;
}

/* ---- gaits ---------------------------------------------------------------- */

void gait_make_stop(gait_t *g)
{
    *g = (gait_t){0};
    g->kind = GAIT_STOP;
}

uint8_t gait_make_swim(gait_t *g, uint16_t centihz, uint16_t amp_dd, int16_t bias_dd)
{
    /* gait.rs: frequency in [0, 3.5] Hz, amplitude in [0, 80] deg, |bias| <=
     * 80 - amplitude. The last is an f64 comparison there, and 96 of the 801
     * exact-boundary cases |bias| + amplitude = 80.0 deg (e.g. 48.2 + 31.8)
     * come out refused by its rounding; here the boundary is accepted. */
    int32_t mag = bias_dd < 0 ? -(int32_t)bias_dd : bias_dd;
    if (centihz > GAIT_MAX_CENTIHZ || amp_dd > GAIT_MAX_PHI_DD ||
        mag + (int32_t)amp_dd > (int32_t)GAIT_MAX_PHI_DD)
        return 1;
    gait_make_stop(g);
    g->kind = GAIT_SWIM;
    g->centihz = centihz;
    g->amp_dd = amp_dd;
    g->bias_dd = bias_dd;
    return 0;
}

uint8_t gait_make_turn(gait_t *g, uint8_t right, uint16_t beat_dd, uint16_t beat_ms, uint16_t restore_ms)
{
    if (beat_dd > GAIT_MAX_PHI_DD || beat_ms < GAIT_MIN_BEAT_MS || beat_ms > GAIT_MAX_BEAT_MS ||
        restore_ms < GAIT_MIN_RESTORE_MS || restore_ms > GAIT_MAX_RESTORE_MS)
        return 1;
    gait_make_stop(g);
    g->kind = GAIT_TURN;
    g->right = right ? 1u : 0u;
    g->amp_dd = beat_dd;
    g->beat_ms = beat_ms;
    g->restore_ms = restore_ms;
    return 0;
}

uint8_t gait_make_servo(gait_t *g, int16_t servo_dd)
{
    if (servo_dd > GAIT_MAX_SERVO_DD || servo_dd < -GAIT_MAX_SERVO_DD)
        return 1;
    gait_make_stop(g);
    g->kind = GAIT_SERVO;
    g->servo = (gait_angle)servo_dd * ((gait_angle)1 << GAIT_Q);
    return 0;
}

/* Round-to-nearest arithmetic shift of a signed value. */
static int32_t shr_round(int64_t v, uint8_t n)
{
    return (int32_t)((v + ((int64_t)1 << (n - 1))) >> n);
}

/* The servo angle of a segment at its current phase (gait.rs servo_deg_at). */
static gait_angle eval(const gait_segment *s)
{
    const gait_t *g = &s->g;
    switch (g->kind) {
    case GAIT_SWIM: {
        /* Phi = A sin(2 pi f t) + bias */
        int32_t sn = gait_trig_q30(s->phase, 5000u, 0);
        gait_angle phi = shr_round((int64_t)g->amp_dd * sn, 30 - GAIT_Q) +
                         (gait_angle)g->bias_dd * ((gait_angle)1 << GAIT_Q);
        return gait_servo_from_phi(phi);
    }
    case GAIT_TURN: {
        /* Beat: half-cosine up to the beat angle; restore: half-cosine back.
         * bend = (1 - cos(pi c/beat))/2, or (1 + cos(pi (c-beat)/restore))/2;
         * in Q31 that is 2^30 -/+ cos in Q30, with no rounding at all. */
        uint32_t bend;
        if (s->phase < g->beat_ms)
            bend = (UINT32_C(1) << 30) - (uint32_t)gait_trig_q30(s->phase, 2u * g->beat_ms, 1);
        else
            bend = (uint32_t)(((int32_t)1 << 30) +
                              gait_trig_q30(s->phase - g->beat_ms, 2u * g->restore_ms, 1));
        gait_angle phi = shr_round((int64_t)g->amp_dd * bend, 31 - GAIT_Q);
        return gait_servo_from_phi(g->right ? -phi : phi);
    }
    case GAIT_SERVO:
        return g->servo;
    default: /* stop: eq. (4) of 0 is 0 */
        return 0;
    }
}

/* Advance a segment's phase by one 20 ms tick. */
static void advance(gait_segment *s)
{
    const gait_t *g = &s->g;
    if (g->kind == GAIT_SWIM) {
        s->phase = (uint16_t)(s->phase + g->centihz);
        while (s->phase >= 5000u)
            s->phase = (uint16_t)(s->phase - 5000u);
    } else if (g->kind == GAIT_TURN) {
        uint16_t cycle = (uint16_t)(g->beat_ms + g->restore_ms);
        s->phase = (uint16_t)(s->phase + 20u);
        while (s->phase >= cycle)
            s->phase = (uint16_t)(s->phase - cycle);
    }
}

void gait_init(gait_gen *gen)
{
    *gen = (gait_gen){0};
    gait_make_stop(&gen->cur.g);
}

uint8_t gait_is_blending(const gait_gen *gen)
{
    return gen->has_prev && gen->since < gen->blend;
}

void gait_set(gait_gen *gen, const gait_t *g, uint8_t blend_ticks)
{
    /* As gait.rs set_with_blend: an interrupted blend fades out from where the
     * output is now (a hold at the last raw sample) rather than nesting. */
    if (gait_is_blending(gen)) {
        gait_make_stop(&gen->prev.g);
        gen->prev.g.kind = GAIT_SERVO;
        gen->prev.g.servo = gen->last;
        gen->prev.phase = 0;
    } else {
        gen->prev = gen->cur;
    }
    gen->has_prev = 1;
    gen->cur.g = *g;
    gen->cur.phase = 0;
    gen->since = 0;
    gen->blend = blend_ticks;
}

int16_t gait_next(gait_gen *gen)
{
    gait_angle raw = eval(&gen->cur);
    if (gait_is_blending(gen)) {
        /* smoothstep s = x^2 (3 - 2x), x = j/B, as an exact fraction */
        int32_t j = gen->since, b = gen->blend;
        int32_t num = j * j * (3 * b - 2 * j);
        int32_t den = b * b * b;
        gait_angle old = eval(&gen->prev);
        int64_t d = ((int64_t)raw - old) * num;
        d = d >= 0 ? (d + den / 2) / den : (d - den / 2) / den;
        raw = (gait_angle)(old + d);
        advance(&gen->prev);
    } else {
        gen->has_prev = 0;
    }
    gen->last = raw;
    advance(&gen->cur);
    if (gen->since < 255u)
        gen->since++;
    gen->tick++;
    /* Quantise to the radio's 0.1 deg, halves away from zero like f64::round. */
    int32_t half = (int32_t)1 << (GAIT_Q - 1);
    if (raw >= 0)
        return (int16_t)((raw + half) >> GAIT_Q);
    return (int16_t)-((-raw + half) >> GAIT_Q);
}

gait_angle gait_last_raw(const gait_gen *gen)
{
    return gen->last;
}
