/* The fish's identity compiled in: the header `shoal fleet add
 * --firmware-header FILE` writes (SHOAL_FISH_ID, SHOAL_KEY[32]), taken as it
 * is. The Makefile passes its path as SHOAL_KEY_HEADER; the Arduino sketch
 * build copies it to src/shoal_key.h. A valid provisioning block in EEPROM
 * overrides both (persist.h). */
#include "keys.h"

#ifdef SHOAL_KEY_HEADER
#include SHOAL_KEY_HEADER
#else
#include "shoal_key.h"
#endif

#if !defined(SHOAL_FISH_ID) || SHOAL_FISH_ID < 1 || SHOAL_FISH_ID > 250
#error "the key header must define SHOAL_FISH_ID in 1..=250"
#endif

typedef char shoal_key_is_32_bytes[(sizeof SHOAL_KEY == 32) ? 1 : -1];

uint8_t keys_compiled_fish(void) { return SHOAL_FISH_ID; }

void keys_compiled_key(uint8_t out[32])
{
    for (uint8_t i = 0; i < 32; i++)
        out[i] = SHOAL_KEY[i];
}
