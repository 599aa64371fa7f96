/* CRC-16/IBM-3740 (a.k.a. CCITT-FALSE): poly 0x1021, init 0xFFFF, no reflection,
 * no final xor. Check value of "123456789" is 0x29B1. */
#ifndef SHOAL_CRC16_H
#define SHOAL_CRC16_H
#include <stdint.h>
#include "port.h"
SHOAL_EXTERN_C_BEGIN

#define CRC16_INIT 0xFFFFu

uint16_t crc16_update(uint16_t crc, uint8_t byte);
uint16_t crc16(const uint8_t *p, uint8_t n);

SHOAL_EXTERN_C_END
#endif
