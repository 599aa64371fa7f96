#include "cobs.h"

uint8_t cobs_encode(const uint8_t *src, uint8_t n, uint8_t *dst)
{
    uint8_t code_at = 0; /* where the current block's code byte goes */
    uint8_t out = 1;
    uint8_t code = 1;
    for (uint8_t i = 0; i < n; i++) {
        if (src[i] == 0) {
            dst[code_at] = code;
            code_at = out++;
            code = 1;
        } else {
            dst[out++] = src[i];
            if (++code == 0xFF) {
                /* A full block of 254 non-zero bytes. Frames here are at most
                 * 56 bytes, so this never runs, but it keeps the encoder
                 * correct for any n. */
                dst[code_at] = code;
                code_at = out++;
                code = 1;
            }
        }
    }
    dst[code_at] = code;
    return out;
}

int16_t cobs_decode(const uint8_t *src, uint8_t n, uint8_t *dst, uint8_t cap)
{
    uint8_t in = 0;
    uint8_t out = 0;
    while (in < n) {
        uint8_t code = src[in++];
        if (code == 0)
            return -1;
        /* The block's code says code-1 data bytes follow; all must be present
         * and non-zero (a zero can only be the delimiter). */
        if ((uint16_t)in + code - 1 > n)
            return -1;
        for (uint8_t k = 1; k < code; k++) {
            uint8_t b = src[in++];
            if (b == 0 || out >= cap)
                return -1;
            dst[out++] = b;
        }
        /* A code below 0xFF stands for a zero after its block, except at the
         * very end, where the zero is the (implicit) delimiter. */
        if (code != 0xFF && in < n) {
            if (out >= cap)
                return -1;
            dst[out++] = 0;
        }
    }
    return out;
}
