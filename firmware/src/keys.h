#ifndef SHOAL_KEYS_H
#define SHOAL_KEYS_H
#include <stdint.h>
#include "port.h"
SHOAL_EXTERN_C_BEGIN
uint8_t keys_compiled_fish(void);
void keys_compiled_key(uint8_t out[32]);
SHOAL_EXTERN_C_END
#endif
