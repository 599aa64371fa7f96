#include "crc16.h"

/* Table-free byte-at-a-time form of the MSB-first 0x1021 CRC: a 512-byte table
 * would cost flash for no gain at 960 bytes/s. Each line folds the polynomial's
 * taps (x^12, x^5, 1) for the 8 bits just shifted in. */
uint16_t crc16_update(uint16_t crc, uint8_t byte)
{
    crc = (uint16_t)((crc >> 8) | (crc << 8));
    crc ^= byte;
    crc ^= (uint16_t)((crc & 0xFFu) >> 4);
    crc ^= (uint16_t)(crc << 12);
    crc ^= (uint16_t)((crc & 0xFFu) << 5);
    return crc;
}

uint16_t crc16(const uint8_t *p, uint8_t n)
{
    uint16_t crc = CRC16_INIT;
    while (n--)
        crc = crc16_update(crc, *p++);
    return crc;
}
