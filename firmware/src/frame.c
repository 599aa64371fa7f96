#include "frame.h"
#include "cobs.h"
#include "crc16.h"

frame_verdict frame_open(const hmac_key *key, uint8_t fish, uint8_t direction,
                         const uint8_t *enc, uint8_t n, uint8_t raw[FRAME_MAX_LEN],
                         frame_view *out)
{
    if (n > FRAME_MAX_ENCODED)
        return FRAME_FRAMING;
    int16_t len = cobs_decode(enc, n, raw, FRAME_MAX_LEN);
    if (len < (int16_t)FRAME_MIN_LEN)
        return FRAME_FRAMING; /* also -1: broken COBS or longer than a frame */
    uint8_t body = (uint8_t)len - FRAME_CRC_LEN;
    uint16_t crc = crc16(raw, body);
    if ((uint8_t)crc != raw[body] || (uint8_t)(crc >> 8) != raw[body + 1])
        return FRAME_CRC;
    uint8_t control = raw[0];
    if ((control >> 6) != FRAME_VERSION || ((control >> 5) & 1u) != direction || raw[1] != fish)
        return FRAME_MALFORMED;
    uint8_t signed_len = body - FRAME_MAC_LEN;
    uint8_t tag[FRAME_MAC_LEN];
    hmac_tag(key, raw, signed_len, tag, FRAME_MAC_LEN);
    /* Constant time: the time taken never says how many bytes matched. */
    uint8_t diff = 0;
    for (uint8_t i = 0; i < FRAME_MAC_LEN; i++)
        diff |= (uint8_t)(tag[i] ^ raw[signed_len + i]);
    if (diff != 0)
        return FRAME_MAC;
    uint64_t seq = 0;
    for (uint8_t i = 0; i < 6; i++)
        seq |= (uint64_t)raw[2 + i] << (8 * i);
    out->type = control & 0x1Fu;
    out->seq = seq;
    out->payload = raw + FRAME_HEADER_LEN;
    out->len = signed_len - FRAME_HEADER_LEN;
    return FRAME_OK;
}

uint8_t frame_seal(const hmac_key *key, uint8_t fish, uint8_t direction, uint64_t seq,
                   uint8_t type, const uint8_t *payload, uint8_t n,
                   uint8_t wire[FRAME_MAX_WIRE])
{
    uint8_t raw[FRAME_MAX_LEN];
    if (n > FRAME_MAX_PAYLOAD)
        return 0;
    raw[0] = (uint8_t)((FRAME_VERSION << 6) | ((direction & 1u) << 5) | (type & 0x1Fu));
    raw[1] = fish;
    for (uint8_t i = 0; i < 6; i++)
        raw[2 + i] = (uint8_t)(seq >> (8 * i));
    for (uint8_t i = 0; i < n; i++)
        raw[FRAME_HEADER_LEN + i] = payload[i];
    uint8_t len = FRAME_HEADER_LEN + n;
    hmac_tag(key, raw, len, raw + len, FRAME_MAC_LEN);
    len += FRAME_MAC_LEN;
    uint16_t crc = crc16(raw, len);
    raw[len++] = (uint8_t)crc;
    raw[len++] = (uint8_t)(crc >> 8);
    uint8_t w = cobs_encode(raw, len, wire);
    wire[w++] = 0;
    return w;
}
