/* SHA-256 (FIPS 180-4) and the truncated HMAC-SHA256 of the radio protocol.
 *
 * Sized for an 8-bit part: the message schedule is the rolling 16-word form
 * (64 bytes of stack instead of 256), the round constants live in flash, and
 * the HMAC key is absorbed once at boot: the inner and outer pad blocks are
 * compressed then and only their 32-byte midstates are kept, so each frame
 * costs two compressions (a frame's signed part is at most 48 bytes, so the
 * inner message plus padding fits one block). */
#ifndef SHOAL_SHA256_H
#define SHOAL_SHA256_H
#include <stdint.h>
#include "port.h"
SHOAL_EXTERN_C_BEGIN

typedef struct {
    uint32_t h[8];
    uint32_t bytes;    /* total message length so far, in bytes */
    uint8_t buf[64];
    uint8_t fill;
} sha256_ctx;

void sha256_init(sha256_ctx *c);
void sha256_update(sha256_ctx *c, const uint8_t *p, uint16_t n);
void sha256_final(sha256_ctx *c, uint8_t out[32]);

/* The key's two midstates (after the ipad and opad blocks). */
typedef struct {
    uint32_t inner[8];
    uint32_t outer[8];
} hmac_key;

/* key_len <= 64 (the fish's keys are 32 bytes). */
void hmac_key_init(hmac_key *k, const uint8_t *key, uint8_t key_len);
/* First `tag_len` (<= 32) bytes of HMAC-SHA256(key, msg). */
void hmac_tag(const hmac_key *k, const uint8_t *msg, uint16_t n, uint8_t *tag, uint8_t tag_len);

SHOAL_EXTERN_C_END
#endif
