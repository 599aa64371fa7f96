/* What the fish keeps in its 1 KiB of EEPROM, as bytes (the AVR layer does the
 * reading and the non-blocking writing; this module only lays records out).
 *
 *   0..38     provisioning (optional): "SHK1", fish id u8, key [32], CRC-16 LE.
 *             If valid it overrides the id and key compiled in from the key
 *             header (so one ELF serves many emulated fish; see README).
 *   39..63    reserved
 *   64..1023  counter ring: 80 slots of 12 bytes, each one record:
 *             fish epoch u32 LE (the boot counter), ground block u40 LE
 *             (last accepted ground seq >> 8; 0 = none yet), CRC-16 LE, 1 spare.
 *
 * Every write goes to the slot after the newest, so wear spreads over 80 slots;
 * a write torn by a power cut fails its CRC and the previous record stands.
 * Records only ever grow (both fields are monotonic), so the newest valid slot
 * is the one with the largest (fish epoch, ground block). */
#ifndef SHOAL_PERSIST_H
#define SHOAL_PERSIST_H
#include <stdint.h>
#include "port.h"
SHOAL_EXTERN_C_BEGIN

#define PROV_ADDR 0u
#define PROV_LEN 39u
#define PERSIST_BASE 64u
#define PERSIST_SLOT_LEN 12u
#define PERSIST_REC_LEN 11u
#define PERSIST_SLOTS 80u
/* Ground frames per stored block: the window persisted is seq >> 8. */
#define PERSIST_GROUND_SHIFT 8u

typedef struct {
    uint32_t fish_epoch;
    uint64_t ground_block; /* 40 bits */
} persist_rec;

void persist_encode(const persist_rec *r, uint8_t out[PERSIST_REC_LEN]);
/* 1 if the bytes hold a record (CRC good), 0 otherwise. */
uint8_t persist_decode(const uint8_t in[PERSIST_REC_LEN], persist_rec *r);
uint16_t persist_slot_addr(uint8_t slot);
/* 1 if a is newer than b. */
uint8_t persist_newer(const persist_rec *a, const persist_rec *b);

void prov_encode(uint8_t fish, const uint8_t key[32], uint8_t out[PROV_LEN]);
uint8_t prov_decode(const uint8_t in[PROV_LEN], uint8_t *fish, uint8_t key[32]);

SHOAL_EXTERN_C_END
#endif
