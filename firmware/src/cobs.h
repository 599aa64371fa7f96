/* Consistent Overhead Byte Stuffing, as the `cobs` crate the ground uses. */
#ifndef SHOAL_COBS_H
#define SHOAL_COBS_H
#include <stdint.h>
#include "port.h"
SHOAL_EXTERN_C_BEGIN

/* Encode n bytes of src into dst (room for n + n/254 + 1 bytes). No delimiter
 * is written. Returns the encoded length. */
uint8_t cobs_encode(const uint8_t *src, uint8_t n, uint8_t *dst);

/* Decode n encoded bytes (no 0x00 delimiter among them) into dst, which has
 * room for cap bytes. Returns the decoded length, or -1 if the input is not
 * valid COBS (a zero byte, a code running past the end) or does not fit. */
int16_t cobs_decode(const uint8_t *src, uint8_t n, uint8_t *dst, uint8_t cap);

SHOAL_EXTERN_C_END
#endif
