#include "persist.h"
#include "crc16.h"

void persist_encode(const persist_rec *r, uint8_t out[PERSIST_REC_LEN])
{
    for (uint8_t i = 0; i < 4; i++)
        out[i] = (uint8_t)(r->fish_epoch >> (8 * i));
    for (uint8_t i = 0; i < 5; i++)
        out[4 + i] = (uint8_t)(r->ground_block >> (8 * i));
    uint16_t crc = crc16(out, 9);
    out[9] = (uint8_t)crc;
    out[10] = (uint8_t)(crc >> 8);
}

uint8_t persist_decode(const uint8_t in[PERSIST_REC_LEN], persist_rec *r)
{
    uint16_t crc = crc16(in, 9);
    if (in[9] != (uint8_t)crc || in[10] != (uint8_t)(crc >> 8))
        return 0;
    /* An erased EEPROM reads 0xFF; its CRC does not match (checked by the host
     * tests), so a blank chip has no record. */
    r->fish_epoch = 0;
    r->ground_block = 0;
    for (uint8_t i = 0; i < 4; i++)
        r->fish_epoch |= (uint32_t)in[i] << (8 * i);
    for (uint8_t i = 0; i < 5; i++)
        r->ground_block |= (uint64_t)in[4 + i] << (8 * i);
    return 1;
}

uint16_t persist_slot_addr(uint8_t slot)
{
    return (uint16_t)(PERSIST_BASE + (uint16_t)slot * PERSIST_SLOT_LEN);
}

uint8_t persist_newer(const persist_rec *a, const persist_rec *b)
{
    if (a->fish_epoch != b->fish_epoch)
        return a->fish_epoch > b->fish_epoch;
    return a->ground_block > b->ground_block;
}

static const uint8_t MAGIC[4] = {'S', 'H', 'K', '1'};

void prov_encode(uint8_t fish, const uint8_t key[32], uint8_t out[PROV_LEN])
{
    for (uint8_t i = 0; i < 4; i++)
        out[i] = MAGIC[i];
    out[4] = fish;
    for (uint8_t i = 0; i < 32; i++)
        out[5 + i] = key[i];
    uint16_t crc = crc16(out, 37);
    out[37] = (uint8_t)crc;
    out[38] = (uint8_t)(crc >> 8);
}

uint8_t prov_decode(const uint8_t in[PROV_LEN], uint8_t *fish, uint8_t key[32])
{
    for (uint8_t i = 0; i < 4; i++)
        if (in[i] != MAGIC[i])
            return 0;
    uint16_t crc = crc16(in, 37);
    if (in[37] != (uint8_t)crc || in[38] != (uint8_t)(crc >> 8))
        return 0;
    if (in[4] < 1 || in[4] > 250)
        return 0;
    *fish = in[4];
    for (uint8_t i = 0; i < 32; i++)
        key[i] = in[5 + i];
    return 1;
}
