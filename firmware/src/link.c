#include "link.h"
#include "persist.h"
#include <string.h>

static uint64_t next_seq(link_t *l)
{
    uint64_t seq = ((uint64_t)l->epoch << 16) | l->index;
    if (++l->index == 0) {
        /* Index wrap: the next epoch, stored so that a reboot starts above it.
         * Saturate rather than wrap, as proto's SeqCounter. */
        if (l->epoch != 0xFFFFFFFFu)
            l->epoch++;
        link_port_persist(l->epoch, l->ground_block);
    }
    return seq;
}

/* Queue a message for link_poll; dropped (and counted) if the outbox is full. */
static void send(link_t *l, uint8_t type, const uint8_t *payload, uint8_t n)
{
    if (l->out_count >= LINK_OUTBOX || n > LINK_OUT_MAX_PAYLOAD) {
        l->n.tx_dropped++;
        return;
    }
    link_out *o = &l->out[(uint8_t)((l->out_head + l->out_count) % LINK_OUTBOX)];
    o->type = type;
    o->len = n;
    memcpy(o->payload, payload, n);
    l->out_count++;
}

uint8_t link_poll(link_t *l)
{
    if (l->out_count == 0)
        return 0;
    link_out *o = &l->out[l->out_head];
    uint8_t wire[FRAME_MAX_WIRE];
    SHOAL_MARK(SHOAL_MARK_SEAL_BEGIN);
    uint8_t w = frame_seal(&l->key, l->fish, DIR_TO_GROUND, next_seq(l), o->type, o->payload, o->len, wire);
    SHOAL_MARK(SHOAL_MARK_SEAL_END);
    l->out_head = (uint8_t)((l->out_head + 1u) % LINK_OUTBOX);
    l->out_count--;
    if (w == 0 || !link_port_send(wire, w))
        l->n.tx_dropped++;
    return 1;
}

uint8_t link_rx_ready(const link_t *l)
{
    return l->out_count + 2u <= LINK_OUTBOX;
}

static void send_hello(link_t *l)
{
    uint8_t p[6] = {
        (uint8_t)LINK_FIRMWARE_VERSION, (uint8_t)(LINK_FIRMWARE_VERSION >> 8),
        LINK_SERVO_RATE_HZ, LINK_SERVO_RATE_HZ / LINK_TICKS_PER_TELEMETRY,
        (uint8_t)LINK_FAILSAFE_MS, (uint8_t)(LINK_FAILSAFE_MS >> 8),
    };
    send(l, MSG_HELLO, p, sizeof p);
}

static void send_ack(link_t *l, uint8_t cmd_id, uint8_t code)
{
    uint8_t p[2] = {cmd_id, code};
    if (code != ACK_OK)
        l->n.refused++;
    send(l, MSG_ACK, p, sizeof p);
}

void link_init(link_t *l, uint8_t fish, const uint8_t key[32], uint32_t epoch,
               uint64_t ground_block)
{
    memset(l, 0, sizeof *l);
    hmac_key_init(&l->key, key, 32);
    l->fish = fish;
    l->epoch = epoch;
    l->ground_block = ground_block;
    if (ground_block != 0) {
        /* Refuse anything at or below the start of the last stored block:
         * every older session's frames, and all but the last < 2 blocks of
         * this one's (docs/firmware.md, "EEPROM"). */
        l->ground_last = ground_block << PERSIST_GROUND_SHIFT;
        l->ground_any = 1;
    }
    gait_init(&l->gait);
    l->failsafe = 1; /* a fish boots in failsafe, tail straight */
    l->battery_40mv = 0;
    send_hello(l);
}

void link_set_battery(link_t *l, uint8_t battery_40mv)
{
    l->battery_40mv = battery_40mv;
}

static uint16_t u16le(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }

/* A command that passed the MAC and the replay window. Acks with
 * 0 ok (applied, or a retry of the last applied cmd_id), 1 out of range,
 * 2 unsupported (a gait kind this firmware does not know), 3 malformed (a
 * payload of the wrong length, a turn direction other than 0 or 1). */
static void on_command(link_t *l, uint8_t type, const uint8_t *p, uint8_t n)
{
    if (n < 1) {
        l->n.malformed++; /* not even a cmd_id to answer to */
        return;
    }
    uint8_t cmd_id = p[0];
    gait_t g;
    uint8_t range;
    if (type == MSG_SET_SERVO) {
        if (n != 3) {
            send_ack(l, cmd_id, ACK_MALFORMED);
            return;
        }
        range = gait_make_servo(&g, (int16_t)u16le(p + 1));
    } else {
        if (n < 2) {
            send_ack(l, cmd_id, ACK_MALFORMED);
            return;
        }
        switch (p[1]) {
        case 0:
            if (n != 2)
                goto malformed;
            gait_make_stop(&g);
            range = 0;
            break;
        case 1:
            if (n != 8)
                goto malformed;
            range = gait_make_swim(&g, u16le(p + 2), u16le(p + 4), (int16_t)u16le(p + 6));
            break;
        case 2:
            if (n != 9 || p[2] > 1)
                goto malformed;
            range = gait_make_turn(&g, p[2], u16le(p + 3), u16le(p + 5), u16le(p + 7));
            break;
        default:
            send_ack(l, cmd_id, ACK_UNSUPPORTED);
            return;
        }
    }
    if (l->any_cmd && cmd_id == l->last_cmd_id) {
        /* A retry of what was just applied: the first ack was lost. */
        l->n.duplicates++;
        send_ack(l, cmd_id, ACK_OK);
        return;
    }
    if (range) {
        send_ack(l, cmd_id, ACK_OUT_OF_RANGE); /* refused, never clamped */
        return;
    }
    gait_set(&l->gait, &g, GAIT_BLEND_TICKS);
    l->last_cmd_id = cmd_id;
    l->any_cmd = 1;
    l->n.applied++;
    send_ack(l, cmd_id, ACK_OK);
    return;
malformed:
    send_ack(l, cmd_id, ACK_MALFORMED);
}

static void on_frame(link_t *l, const uint8_t *enc, uint8_t n)
{
    uint8_t raw[FRAME_MAX_LEN];
    frame_view f;
    SHOAL_MARK(SHOAL_MARK_VERIFY_BEGIN);
    frame_verdict v = frame_open(&l->key, l->fish, DIR_TO_FISH, enc, n, raw, &f);
    SHOAL_MARK(SHOAL_MARK_VERIFY_END);
    switch (v) {
    case FRAME_OK:
        break;
    case FRAME_FRAMING:
    case FRAME_CRC:
        l->n.crc_errors++;
        return;
    case FRAME_MALFORMED:
        l->n.malformed++;
        return;
    case FRAME_MAC:
    default:
        l->n.mac_rejects++;
        return;
    }
    /* Authentic. The window moves only now, so forgeries cannot push it. */
    if (l->ground_any && f.seq <= l->ground_last) {
        l->n.replay_rejects++;
        return;
    }
    l->ground_last = f.seq;
    l->ground_any = 1;
    uint64_t block = f.seq >> PERSIST_GROUND_SHIFT;
    if (block != l->ground_block) {
        l->ground_block = block;
        link_port_persist(l->epoch, block);
    }
    /* Any valid frame is hearing the ground. */
    l->last_heard_tick = l->gait.tick;
    l->heard = 1;
    if (l->failsafe) {
        l->failsafe = 0;
        send_hello(l);
    }
    switch (f.type) {
    case MSG_HEARTBEAT:
        if (f.len != 0)
            l->n.malformed++;
        break;
    case MSG_SET_GAIT:
    case MSG_SET_SERVO:
        on_command(l, f.type, f.payload, f.len);
        break;
    default:
        /* Fish-bound frames that are not commands (or unknown types): no
         * cmd_id to ack, nothing to do but count. */
        l->n.malformed++;
        break;
    }
}

uint8_t link_rx(link_t *l, uint8_t byte)
{
    if (byte != 0) {
        if (l->rx_discarding)
            return 0;
        if (l->rx_len >= FRAME_MAX_ENCODED) {
            /* More than 57 bytes without a delimiter: line noise. Count it once
             * and drop everything up to the next 0x00. */
            l->rx_discarding = 1;
            l->rx_len = 0;
            l->n.crc_errors++;
            return 0;
        }
        l->rx[l->rx_len++] = byte;
        return 0;
    }
    uint8_t n = l->rx_len;
    l->rx_len = 0;
    if (l->rx_discarding) {
        l->rx_discarding = 0; /* the tail of a run already counted */
        return 0;
    }
    if (n == 0)
        return 0; /* back-to-back delimiters: idle line */
    SHOAL_MARK(SHOAL_MARK_OPEN_BEGIN);
    on_frame(l, l->rx, n);
    SHOAL_MARK(SHOAL_MARK_OPEN_END);
    return 1;
}

static void send_telemetry(link_t *l)
{
    uint8_t p[7 + 2 * LINK_MAX_SAMPLES];
    uint8_t n = l->n_pending;
    uint8_t absolute = (n == 1);
    for (uint8_t i = 1; i < n; i++) {
        int16_t d = (int16_t)(l->pending[i] - l->pending[i - 1]);
        if (d < -128 || d > 127)
            absolute = 1;
    }
    uint8_t state = l->gait.cur.g.kind & 7u;
    if (l->failsafe)
        state |= 1u << 3;
    if (absolute)
        state |= 1u << 4;
    p[0] = (uint8_t)l->pending_tick;
    p[1] = (uint8_t)(l->pending_tick >> 8);
    p[2] = state;
    p[3] = l->battery_40mv;
    p[4] = (uint8_t)l->n.crc_errors;
    p[5] = (uint8_t)l->n.mac_rejects;
    p[6] = (uint8_t)l->n.replay_rejects;
    uint8_t len = 7;
    for (uint8_t i = 0; i < n; i++) {
        if (absolute || i == 0) {
            p[len++] = (uint8_t)l->pending[i];
            p[len++] = (uint8_t)((uint16_t)l->pending[i] >> 8);
        } else {
            p[len++] = (uint8_t)(int8_t)(l->pending[i] - l->pending[i - 1]);
        }
    }
    l->n_pending = 0;
    send(l, MSG_TELEMETRY, p, len);
}

int16_t link_tick(link_t *l)
{
    uint32_t tick = l->gait.tick;
    uint8_t silent = !l->heard || (uint32_t)(tick - l->last_heard_tick) >= LINK_FAILSAFE_TICKS;
    if (silent && !l->failsafe) {
        /* The ground is gone: straighten the tail over 0.5 s. last_cmd_id is
         * kept, so a late retry of the last command is still not re-applied. */
        gait_t stop;
        l->failsafe = 1;
        gait_make_stop(&stop);
        gait_set(&l->gait, &stop, GAIT_FAILSAFE_BLEND_TICKS);
    }
    int16_t servo = gait_next(&l->gait);
    if (l->n_pending == 0)
        l->pending_tick = (uint16_t)tick;
    if (l->n_pending < LINK_MAX_SAMPLES)
        l->pending[l->n_pending++] = servo;
    if (l->n_pending >= LINK_TICKS_PER_TELEMETRY)
        send_telemetry(l);
    return servo;
}
