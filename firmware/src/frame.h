/* Frames of docs/protocol.md: seal (MAC, CRC, COBS, delimiter) and open (every
 * receive check up to and including the MAC; replay and payload are the link's).
 *
 *   0      control  version (7-6) = 1 | direction (5) | type (4-0)
 *   1      fish id
 *   2..7   seq      u48 LE = epoch u32 << 16 | index u16
 *   8..    payload  0..40 bytes
 *   +6     MAC      HMAC-SHA256(key, bytes 0..8+n)[0..6]
 *   +2     CRC      CRC-16/IBM-3740 of everything before, LE
 */
#ifndef SHOAL_FRAME_H
#define SHOAL_FRAME_H
#include <stdint.h>
#include "port.h"
#include "sha256.h"
SHOAL_EXTERN_C_BEGIN

#define FRAME_VERSION 1u
#define FRAME_HEADER_LEN 8u
#define FRAME_MAC_LEN 6u
#define FRAME_CRC_LEN 2u
#define FRAME_MAX_PAYLOAD 40u
#define FRAME_MIN_LEN (FRAME_HEADER_LEN + FRAME_MAC_LEN + FRAME_CRC_LEN) /* 16 */
#define FRAME_MAX_LEN (FRAME_MIN_LEN + FRAME_MAX_PAYLOAD)                /* 56 */
#define FRAME_MAX_ENCODED (FRAME_MAX_LEN + 1u)                           /* 57, COBS adds one */
#define FRAME_MAX_WIRE (FRAME_MAX_ENCODED + 1u)                          /* 58, with the 0x00 */

#define DIR_TO_FISH 0u
#define DIR_TO_GROUND 1u

#define SEQ_MAX 0xFFFFFFFFFFFFull

typedef enum {
    FRAME_OK = 0,
    FRAME_FRAMING,   /* COBS broken, too short, too long */
    FRAME_CRC,       /* bit errors */
    FRAME_MALFORMED, /* version, direction or fish id wrong */
    FRAME_MAC,       /* wrong key or forgery */
} frame_verdict;

typedef struct {
    uint8_t type;
    uint64_t seq;
    const uint8_t *payload; /* points into the caller's raw buffer */
    uint8_t len;
} frame_view;

/* Open the n bytes received between two delimiters. `raw` (FRAME_MAX_LEN bytes)
 * receives the decoded frame; on FRAME_OK `out` describes it. Checks in the
 * order of the protocol: length, COBS, CRC, version/direction/fish, MAC (in
 * constant time). Nothing of the payload is looked at. */
frame_verdict frame_open(const hmac_key *key, uint8_t fish, uint8_t direction,
                         const uint8_t *enc, uint8_t n, uint8_t raw[FRAME_MAX_LEN],
                         frame_view *out);

/* Seal a message: writes COBS(frame) and the 0x00 delimiter into `wire`
 * (FRAME_MAX_WIRE bytes) and returns the number of bytes, or 0 if the payload
 * is too long. */
uint8_t frame_seal(const hmac_key *key, uint8_t fish, uint8_t direction, uint64_t seq,
                   uint8_t type, const uint8_t *payload, uint8_t n,
                   uint8_t wire[FRAME_MAX_WIRE]);

SHOAL_EXTERN_C_END
#endif
