/* Host tests of the firmware's pure modules (the same .c files the AVR build
 * compiles): known-answer tests of the primitives, and the link's behaviour
 * as services/sim/src/firmware.rs's tests state it. `make -C firmware test`. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../src/cobs.h"
#include "../src/crc16.h"
#include "../src/frame.h"
#include "../src/gait.h"
#include "../src/link.h"
#include "../src/persist.h"
#include "../src/sha256.h"

static int failures;
#define CHECK(c)                                                                 \
    do {                                                                         \
        if (!(c)) {                                                              \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #c); \
            failures++;                                                          \
        }                                                                        \
    } while (0)

/* ---- platform hooks: capture what the link sends and stores ---- */
static uint8_t sent[8192];
static unsigned sent_len;
static unsigned persists;
static persist_rec last_persist;
static int tx_full;

uint8_t link_port_send(const uint8_t *wire, uint8_t n)
{
    if (tx_full || sent_len + n > sizeof sent)
        return 0;
    memcpy(sent + sent_len, wire, n);
    sent_len += n;
    return 1;
}

void link_port_persist(uint32_t epoch, uint64_t ground_block)
{
    persists++;
    last_persist.fish_epoch = epoch;
    last_persist.ground_block = ground_block;
}

static void hex(const char *s, uint8_t *out)
{
    while (*s) {
        unsigned v;
        sscanf(s, "%2x", &v);
        *out++ = (uint8_t)v;
        s += 2;
    }
}

static void test_primitives(void)
{
    CHECK(crc16((const uint8_t *)"123456789", 9) == 0x29B1);

    uint8_t d[32], want[32];
    sha256_ctx c;
    sha256_init(&c);
    sha256_update(&c, (const uint8_t *)"abc", 3);
    sha256_final(&c, d);
    hex("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad", want);
    CHECK(!memcmp(d, want, 32));
    /* two blocks, and a length that puts the padding in a second block */
    const char *m = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
    sha256_init(&c);
    sha256_update(&c, (const uint8_t *)m, (uint16_t)strlen(m));
    sha256_final(&c, d);
    hex("248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1", want);
    CHECK(!memcmp(d, want, 32));

    /* RFC 4231 test case 2 (key "Jefe") and 1 (key 0x0b x 20), truncated */
    hmac_key k;
    uint8_t tag[32];
    hmac_key_init(&k, (const uint8_t *)"Jefe", 4);
    hmac_tag(&k, (const uint8_t *)"what do ya want for nothing?", 28, tag, 32);
    hex("5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843", want);
    CHECK(!memcmp(tag, want, 32));
    uint8_t key20[20];
    memset(key20, 0x0b, sizeof key20);
    hmac_key_init(&k, key20, 20);
    hmac_tag(&k, (const uint8_t *)"Hi There", 8, tag, 6);
    hex("b0344c61d8db", want);
    CHECK(!memcmp(tag, want, 6));

    /* COBS: round trips, and every byte string decodes safely */
    uint8_t src[60], enc[64], dec[64];
    for (unsigned trial = 0; trial < 20000; trial++) {
        uint8_t n = (uint8_t)(rand() % 57);
        for (uint8_t i = 0; i < n; i++)
            src[i] = (rand() % 4 == 0) ? 0 : (uint8_t)rand();
        uint8_t e = cobs_encode(src, n, enc);
        CHECK(e == n + 1);
        for (uint8_t i = 0; i < e; i++)
            CHECK(enc[i] != 0);
        CHECK(cobs_decode(enc, e, dec, sizeof dec) == n);
        CHECK(!memcmp(src, dec, n));
        /* garbage: never writes past cap */
        uint8_t g = (uint8_t)(rand() % 64);
        for (uint8_t i = 0; i < g; i++)
            enc[i] = (uint8_t)rand();
        uint8_t small[16];
        int16_t r = cobs_decode(enc, g, small, sizeof small);
        CHECK(r <= (int16_t)sizeof small);
    }

    /* EEPROM records: round trip; an erased or torn slot is no record */
    persist_rec r = {0x01020304u, 0x0a0b0c0d0eull}, back;
    uint8_t rec[PERSIST_REC_LEN];
    persist_encode(&r, rec);
    CHECK(persist_decode(rec, &back) && back.fish_epoch == r.fish_epoch && back.ground_block == r.ground_block);
    rec[3] ^= 1;
    CHECK(!persist_decode(rec, &back));
    memset(rec, 0xFF, sizeof rec);
    CHECK(!persist_decode(rec, &back));
    memset(rec, 0x00, sizeof rec);
    CHECK(!persist_decode(rec, &back));
    uint8_t prov[PROV_LEN], key[32], fish;
    for (int i = 0; i < 32; i++)
        key[i] = (uint8_t)i;
    prov_encode(7, key, prov);
    memset(key, 0, 32);
    CHECK(prov_decode(prov, &fish, key) && fish == 7 && key[31] == 31);
    memset(prov, 0xFF, sizeof prov);
    CHECK(!prov_decode(prov, &fish, key));
}

/* ---- a little ground, to talk to the link ---- */
static const uint8_t KEY[32] = {4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4,
                                4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4};
#define FISH 2
static hmac_key gkey;
static uint64_t gseq = (uint64_t)1000 << 16;

static void deliver(link_t *l, const uint8_t *wire, uint8_t n)
{
    for (uint8_t i = 0; i < n; i++)
        link_rx(l, wire[i]);
}

static void ground_send(link_t *l, uint64_t seq, uint8_t type, const uint8_t *p, uint8_t n)
{
    uint8_t wire[FRAME_MAX_WIRE];
    uint8_t w = frame_seal(&gkey, FISH, DIR_TO_FISH, seq, type, p, n, wire);
    deliver(l, wire, w);
}

/* The links under test: their outboxes are sealed before looking at the wire. */
static link_t *links[4];
static int nlinks;
static void track(link_t *l) { links[nlinks++] = l; }
static void flush_all(void)
{
    for (int i = 0; i < nlinks; i++)
        while (link_poll(links[i]))
            ;
}

/* Decode everything the fish sent since the last call. */
typedef struct {
    uint8_t type;
    uint8_t p[FRAME_MAX_PAYLOAD];
    uint8_t len;
    uint64_t seq;
} msg;
static int received(msg *out, int max)
{
    int count = 0;
    unsigned start = 0;
    flush_all();
    for (unsigned i = 0; i < sent_len; i++) {
        if (sent[i] != 0)
            continue;
        uint8_t raw[FRAME_MAX_LEN];
        frame_view f;
        frame_verdict v = frame_open(&gkey, FISH, DIR_TO_GROUND, sent + start, (uint8_t)(i - start), raw, &f);
        CHECK(v == FRAME_OK);
        if (v == FRAME_OK && count < max) {
            out[count].type = f.type;
            out[count].len = f.len;
            out[count].seq = f.seq;
            memcpy(out[count].p, f.payload, f.len);
            count++;
        }
        start = i + 1;
    }
    CHECK(start == sent_len);
    sent_len = 0;
    return count;
}

static void set_swim(link_t *l, uint8_t cmd_id, uint16_t chz, uint16_t amp, int16_t bias)
{
    uint8_t p[8] = {cmd_id, 1, (uint8_t)chz, (uint8_t)(chz >> 8), (uint8_t)amp, (uint8_t)(amp >> 8),
                    (uint8_t)bias, (uint8_t)((uint16_t)bias >> 8)};
    ground_send(l, ++gseq, MSG_SET_GAIT, p, 8);
}

static int acks_with(msg *m, int n, uint8_t cmd_id, uint8_t code)
{
    int k = 0;
    for (int i = 0; i < n; i++)
        if (m[i].type == MSG_ACK && m[i].len == 2 && m[i].p[0] == cmd_id && m[i].p[1] == code)
            k++;
    return k;
}

static void test_link(void)
{
    link_t l;
    msg m[64];
    int n;
    hmac_key_init(&gkey, KEY, 32);

    link_init(&l, FISH, KEY, 5, 0);
    track(&l);
    n = received(m, 64);
    CHECK(n == 1 && m[0].type == MSG_HELLO && m[0].len == 6 && m[0].seq == ((uint64_t)5 << 16));
    CHECK(m[0].p[2] == 50 && m[0].p[3] == 10 && m[0].p[4] == (1000 & 0xFF) && m[0].p[5] == (1000 >> 8));
    CHECK(l.failsafe);

    /* retried command: acked twice, applied once; leaving failsafe says Hello */
    set_swim(&l, 9, 100, 300, 0);
    set_swim(&l, 9, 100, 300, 0);
    n = received(m, 64);
    CHECK(n == 3 && m[0].type == MSG_HELLO);
    CHECK(acks_with(m, n, 9, ACK_OK) == 2);
    CHECK(l.n.applied == 1 && l.n.duplicates == 1 && !l.failsafe);

    /* out of range: refused, never clamped */
    set_swim(&l, 10, 100, 1200, 0);
    n = received(m, 64);
    CHECK(acks_with(m, n, 10, ACK_OUT_OF_RANGE) == 1 && l.n.applied == 1);

    /* unknown gait kind: 2; bad direction, wrong length: 3 */
    uint8_t unk[2] = {11, 7};
    ground_send(&l, ++gseq, MSG_SET_GAIT, unk, 2);
    uint8_t dir2[9] = {12, 2, 2, 0x20, 0x03, 167, 0, 0x1d, 0x02};
    ground_send(&l, ++gseq, MSG_SET_GAIT, dir2, 9);
    uint8_t shortswim[5] = {13, 1, 100, 0, 0};
    ground_send(&l, ++gseq, MSG_SET_GAIT, shortswim, 5);
    uint8_t servo4[4] = {14, 0, 0, 0};
    ground_send(&l, ++gseq, MSG_SET_SERVO, servo4, 4);
    n = received(m, 64);
    CHECK(acks_with(m, n, 11, ACK_UNSUPPORTED) == 1);
    CHECK(acks_with(m, n, 12, ACK_MALFORMED) == 1);
    CHECK(acks_with(m, n, 13, ACK_MALFORMED) == 1);
    CHECK(acks_with(m, n, 14, ACK_MALFORMED) == 1);

    /* replay: the same seq again is refused and not acked */
    uint8_t p[3] = {20, 0x2c, 0x01}; /* servo 30.0 deg */
    ground_send(&l, ++gseq, MSG_SET_SERVO, p, 3);
    uint16_t rr = l.n.replay_rejects;
    ground_send(&l, gseq, MSG_SET_SERVO, p, 3);
    ground_send(&l, gseq - 5, MSG_SET_SERVO, p, 3);
    n = received(m, 64);
    CHECK(acks_with(m, n, 20, ACK_OK) == 1 && l.n.replay_rejects == rr + 2);

    /* bad MAC: a frame sealed with another key is counted, not heard */
    hmac_key other;
    uint8_t k2[32] = {5};
    hmac_key_init(&other, k2, 32);
    uint8_t wire[FRAME_MAX_WIRE];
    uint8_t w = frame_seal(&other, FISH, DIR_TO_FISH, gseq + 100, MSG_HEARTBEAT, NULL, 0, wire);
    deliver(&l, wire, w);
    CHECK(l.n.mac_rejects == 1 && l.ground_last == gseq);
    /* a flipped bit: CRC */
    w = frame_seal(&gkey, FISH, DIR_TO_FISH, gseq + 1, MSG_HEARTBEAT, NULL, 0, wire);
    wire[3] ^= 0x10;
    deliver(&l, wire, w);
    CHECK(l.n.crc_errors == 1);
    /* reflected frame (direction to ground): malformed */
    w = frame_seal(&gkey, FISH, DIR_TO_GROUND, gseq + 1, MSG_HEARTBEAT, NULL, 0, wire);
    deliver(&l, wire, w);
    CHECK(l.n.malformed >= 1 && l.ground_last == gseq);
    /* an overlong run is one framing error */
    uint16_t ce = l.n.crc_errors;
    for (int i = 0; i < 300; i++)
        link_rx(&l, 0x55);
    link_rx(&l, 0);
    CHECK(l.n.crc_errors == ce + 1);
    received(m, 64);

    /* the servo hold: 30 deg, then failsafe after 1 s of silence, smoothly */
    int16_t trace[150];
    for (int i = 0; i < 150; i++) {
        trace[i] = link_tick(&l);
        while (link_poll(&l)) /* as the main loop: seal what the tick queued */
            ;
    }
    CHECK(trace[40] == 300);
    CHECK(l.failsafe);
    int straight = 0;
    for (int i = 149; i >= 0; i--)
        if (trace[i] != 0) {
            straight = i + 1;
            break;
        }
    CHECK(straight <= 50 + 25 + 1 + 15);
    for (int i = 46; i < 150; i++)
        CHECK(abs(trace[i] - trace[i - 1]) < 20);

    /* telemetry: 10 Hz, every commanded sample, delta coded when it fits */
    n = received(m, 64);
    int16_t got[200];
    int ng = 0, tele = 0;
    for (int i = 0; i < n; i++) {
        if (m[i].type != MSG_TELEMETRY)
            continue;
        tele++;
        uint8_t state = m[i].p[2];
        const uint8_t *s = m[i].p + 7;
        int len = m[i].len - 7;
        if (state & 0x10) {
            for (int j = 0; j < len; j += 2)
                got[ng++] = (int16_t)(s[j] | (s[j + 1] << 8));
        } else {
            int16_t cur = (int16_t)(s[0] | (s[1] << 8));
            got[ng++] = cur;
            for (int j = 2; j < len; j++)
                got[ng++] = cur = (int16_t)(cur + (int8_t)s[j]);
        }
        CHECK(m[i].len == 7 + ((state & 0x10) ? 10 : 6));
    }
    CHECK(tele == 30 && ng == 150);
    for (int i = 0; i < 150 && i < ng; i++)
        CHECK(got[i] == trace[i]);

    /* heard again: Hello, out of failsafe, gait stays stopped until a command */
    ground_send(&l, ++gseq, MSG_HEARTBEAT, NULL, 0);
    n = received(m, 64);
    CHECK(n == 1 && m[0].type == MSG_HELLO && !l.failsafe);

    /* the ground window is persisted every 256 frames */
    unsigned before = persists;
    for (int i = 0; i < 600; i++)
        ground_send(&l, ++gseq, MSG_HEARTBEAT, NULL, 0);
    CHECK(persists - before >= 2 && persists - before <= 3);
    CHECK(last_persist.ground_block == (gseq >> 8));

    /* a reboot with the stored window refuses an old recorded command */
    link_t l2;
    link_init(&l2, FISH, KEY, 6, gseq >> 8);
    track(&l2);
    received(m, 64);
    ground_send(&l2, (uint64_t)1000 << 16 | 3, MSG_SET_SERVO, p, 3);
    CHECK(l2.n.replay_rejects == 1 && l2.failsafe);
    ground_send(&l2, gseq + 1, MSG_HEARTBEAT, NULL, 0);
    CHECK(l2.n.replay_rejects == 1 && !l2.failsafe);

    /* index wrap: next epoch, persisted */
    received(m, 64);
    link_t l3;
    link_init(&l3, FISH, KEY, 9, 0);
    track(&l3);
    CHECK(received(m, 64) == 1);
    l3.index = 0xFFFF;
    before = persists;
    for (int i = 0; i < 5; i++)
        link_tick(&l3);
    n = received(m, 64);
    CHECK(persists == before + 1 && last_persist.fish_epoch == 10 && l3.epoch == 10);
    CHECK(n == 1 && m[0].seq == ((uint64_t)9 << 16 | 0xFFFF));

    /* a full TX queue drops frames whole */
    tx_full = 1;
    for (int i = 0; i < 5; i++)
        link_tick(&l3);
    flush_all();
    tx_full = 0;
    CHECK(l3.n.tx_dropped == 1 && received(m, 64) == 0);

    /* fuzz: mutated authentic frames (bit flips, cuts, splices) never break it
     * and are never accepted */
    uint16_t applied_before = l3.n.applied;
    for (int trial = 0; trial < 50000; trial++) {
        uint8_t payload[40];
        uint8_t plen = (uint8_t)(rand() % 41);
        for (uint8_t i = 0; i < plen; i++)
            payload[i] = (uint8_t)rand();
        payload[0] = 200; /* a cmd_id never used, so an accepted one would show */
        w = frame_seal(&gkey, FISH, DIR_TO_FISH, ++gseq, (uint8_t)(1 + rand() % 2), payload, plen, wire);
        uint8_t flips = (uint8_t)(1 + rand() % 3);
        for (uint8_t k = 0; k < flips; k++)
            wire[rand() % (w - 1)] ^= (uint8_t)(1u << (rand() % 8));
        uint8_t cut = (uint8_t)(rand() % 4 == 0 ? rand() % w : w);
        deliver(&l3, wire, cut);
        if (cut != w)
            link_rx(&l3, 0);
        if (trial % 5 == 0)
            flush_all();
        sent_len = 0;
    }
    /* A flipped bit that keeps the CRC (1 in 65536) still fails the MAC. */
    CHECK(l3.n.applied == applied_before);

    /* fuzz: random bytes and mutated frames never break it */
    for (int trial = 0; trial < 200000; trial++) {
        uint8_t b = (uint8_t)rand();
        if (rand() % 8 == 0)
            b = 0;
        link_rx(&l3, b);
        if (trial % 1000 == 0) {
            w = frame_seal(&gkey, FISH, DIR_TO_FISH, ++gseq, (uint8_t)(rand() % 32), (const uint8_t *)"0123456789012345678901234567890123456789",
                           (uint8_t)(rand() % 41), wire);
            deliver(&l3, wire, w);
        }
        if (trial % 97 == 0)
            link_tick(&l3);
        if (trial % 13 == 0)
            flush_all();
        sent_len = 0;
    }
}

int main(void)
{
    srand(16);
    test_primitives();
    test_link();
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("firmware host tests: ok\n");
    return 0;
}
