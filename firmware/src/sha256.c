#include "sha256.h"
#include <string.h>

static const uint32_t K[64] SHOAL_FLASH = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2,
};

static const uint32_t H0[8] SHOAL_FLASH = {
    0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19,
};

static void load_h0(uint32_t h[8])
{
    for (uint8_t i = 0; i < 8; i++)
        h[i] = SHOAL_FLASH_U32(&H0[i]);
}

/* Rotate right by a constant. On the AVR a 32-bit shift by n costs n
 * single-bit steps through four registers, and SHA-256 rotates 12 times a
 * round, so there it is composed of a byte rotation (register moves) and at
 * most 4 one-bit rotations (6 cycles each, inline assembly): 2.5x faster
 * compression than the plain expression. Elsewhere it is the plain expression. */
#ifdef __AVR__
static inline __attribute__((always_inline)) uint32_t ror1(uint32_t x)
{
    __asm__("bst %A0, 0\n\tlsr %D0\n\tror %C0\n\tror %B0\n\tror %A0\n\tbld %D0, 7" : "+r"(x));
    return x;
}
static inline __attribute__((always_inline)) uint32_t rol1(uint32_t x)
{
    __asm__("bst %D0, 7\n\tlsl %A0\n\trol %B0\n\trol %C0\n\trol %D0\n\tbld %A0, 0" : "+r"(x));
    return x;
}
static inline __attribute__((always_inline)) uint32_t ror(uint32_t x, uint8_t n)
{
    uint8_t bytes = (uint8_t)((n + 4u) / 8u); /* nearest whole bytes */
    int8_t bits = (int8_t)(n - 8u * bytes);   /* then -4..3 bits */
    if (bytes == 1)
        x = (x >> 8) | (x << 24);
    else if (bytes == 2)
        x = (x >> 16) | (x << 16);
    else if (bytes == 3)
        x = (x >> 24) | (x << 8);
    if (bits >= 1) x = ror1(x);
    if (bits >= 2) x = ror1(x);
    if (bits >= 3) x = ror1(x);
    if (bits <= -1) x = rol1(x);
    if (bits <= -2) x = rol1(x);
    if (bits <= -3) x = rol1(x);
    if (bits <= -4) x = rol1(x);
    return x;
}
#else
static inline uint32_t ror(uint32_t x, uint8_t n) { return (x >> n) | (x << (32 - n)); }
#endif

static uint32_t be32(const uint8_t *p)
{
    return ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | p[3];
}

/* One round, with the eight working variables renamed rather than moved
 * (eight rounds per loop pass): on the AVR each move of a 32-bit variable is
 * four loads and four stores, as the state does not fit the registers. */
#define ROUND(a, b, c, d, e, f, g, h, i)                                                   \
    do {                                                                               \
        uint32_t wi;                                                                   \
        if ((i) < 16) {                                                                \
            wi = w[(i) & 15];                                                          \
        } else {                                                                       \
            uint32_t w15 = w[((i) + 1) & 15], w2 = w[((i) + 14) & 15];                 \
            uint32_t s0 = ror(w15, 7) ^ ror(w15, 18) ^ (w15 >> 3);                     \
            uint32_t s1 = ror(w2, 17) ^ ror(w2, 19) ^ (w2 >> 10);                      \
            wi = w[(i) & 15] = w[(i) & 15] + s0 + w[((i) + 9) & 15] + s1;              \
        }                                                                              \
        uint32_t t1 = h + (ror(e, 6) ^ ror(e, 11) ^ ror(e, 25)) + ((e & f) ^ (~e & g)) + \
                      SHOAL_FLASH_U32(&K[i]) + wi;                                     \
        uint32_t t2 = (ror(a, 2) ^ ror(a, 13) ^ ror(a, 22)) + ((a & b) ^ (a & c) ^ (b & c)); \
        d += t1;                                                                       \
        h = t1 + t2;                                                                   \
    } while (0)

static void compress(uint32_t st[8], const uint8_t block[64])
{
    uint32_t w[16];
    uint32_t a = st[0], b = st[1], c = st[2], d = st[3], e = st[4], f = st[5], g = st[6], h = st[7];
    for (uint8_t i = 0; i < 16; i++)
        w[i] = be32(block + 4 * i);
    for (uint8_t i = 0; i < 64; i += 8) {
        ROUND(a, b, c, d, e, f, g, h, i);
        ROUND(h, a, b, c, d, e, f, g, i + 1);
        ROUND(g, h, a, b, c, d, e, f, i + 2);
        ROUND(f, g, h, a, b, c, d, e, i + 3);
        ROUND(e, f, g, h, a, b, c, d, i + 4);
        ROUND(d, e, f, g, h, a, b, c, i + 5);
        ROUND(c, d, e, f, g, h, a, b, i + 6);
        ROUND(b, c, d, e, f, g, h, a, i + 7);
    }
    st[0] += a; st[1] += b; st[2] += c; st[3] += d;
    st[4] += e; st[5] += f; st[6] += g; st[7] += h;
}

void sha256_init(sha256_ctx *c)
{
    load_h0(c->h);
    c->bytes = 0;
    c->fill = 0;
}

void sha256_update(sha256_ctx *c, const uint8_t *p, uint16_t n)
{
    c->bytes += n;
    while (n--) {
        c->buf[c->fill++] = *p++;
        if (c->fill == 64) {
            compress(c->h, c->buf);
            c->fill = 0;
        }
    }
}

void sha256_final(sha256_ctx *c, uint8_t out[32])
{
    uint32_t bits = c->bytes * 8u; /* messages here are far below 512 MiB */
    c->buf[c->fill++] = 0x80;
    if (c->fill > 56) {
        while (c->fill < 64)
            c->buf[c->fill++] = 0;
        compress(c->h, c->buf);
        c->fill = 0;
    }
    while (c->fill < 60)
        c->buf[c->fill++] = 0; /* includes the top 32 bits of the 64-bit length */
    c->buf[60] = (uint8_t)(bits >> 24);
    c->buf[61] = (uint8_t)(bits >> 16);
    c->buf[62] = (uint8_t)(bits >> 8);
    c->buf[63] = (uint8_t)bits;
    compress(c->h, c->buf);
    for (uint8_t i = 0; i < 8; i++) {
        out[4 * i] = (uint8_t)(c->h[i] >> 24);
        out[4 * i + 1] = (uint8_t)(c->h[i] >> 16);
        out[4 * i + 2] = (uint8_t)(c->h[i] >> 8);
        out[4 * i + 3] = (uint8_t)c->h[i];
    }
}

void hmac_key_init(hmac_key *k, const uint8_t *key, uint8_t key_len)
{
    /* Keys here are 32 bytes. RFC 2104 hashes a key longer than the 64-byte
     * block first; that is not needed and its 105-byte context would sit on
     * the stack at boot, so longer keys are cut at 64 (callers pass 32). */
    uint8_t block[64];
    if (key_len > 64)
        key_len = 64;
    for (uint8_t i = 0; i < 64; i++)
        block[i] = (uint8_t)((i < key_len ? key[i] : 0) ^ 0x36);
    load_h0(k->inner);
    compress(k->inner, block);
    for (uint8_t i = 0; i < 64; i++)
        block[i] ^= 0x36 ^ 0x5c;
    load_h0(k->outer);
    compress(k->outer, block);
    /* Do not leave key material on the stack. */
    memset(block, 0, sizeof block);
}

void hmac_tag(const hmac_key *k, const uint8_t *msg, uint16_t n, uint8_t *tag, uint8_t tag_len)
{
    sha256_ctx c;
    uint8_t inner[32];
    memcpy(c.h, k->inner, sizeof c.h);
    c.bytes = 64;
    c.fill = 0;
    sha256_update(&c, msg, n);
    sha256_final(&c, inner);
    memcpy(c.h, k->outer, sizeof c.h);
    c.bytes = 64;
    c.fill = 0;
    sha256_update(&c, inner, 32);
    sha256_final(&c, inner);
    if (tag_len > 32)
        tag_len = 32;
    memcpy(tag, inner, tag_len);
}
