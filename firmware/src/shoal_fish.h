/* Entry points of the firmware, for main() here and for the Arduino sketch's
 * setup() and loop(). */
#ifndef SHOAL_FISH_H
#define SHOAL_FISH_H
#include "port.h"
SHOAL_EXTERN_C_BEGIN
void shoal_setup(void);
void shoal_loop_once(void);
SHOAL_EXTERN_C_END
#endif
