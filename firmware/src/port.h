/* Portability shim for the pure modules: the only thing they need from the
 * target is a way to keep constant tables in flash. On the AVR a plain `const`
 * array is copied into the 2 KiB of RAM at boot, so tables (SHA-256's round
 * constants) go to program memory and are read with LPM; on a host they are
 * ordinary constants. No register, no pin, no timer lives in a pure module. */
#ifndef SHOAL_PORT_H
#define SHOAL_PORT_H

#include <stdint.h>

#ifdef __AVR__
#include <avr/pgmspace.h>
#define SHOAL_FLASH PROGMEM
#define SHOAL_FLASH_U32(p) pgm_read_dword(p)
#else
#define SHOAL_FLASH
#define SHOAL_FLASH_U32(p) (*(p))
#endif

#ifdef __cplusplus
#define SHOAL_EXTERN_C_BEGIN extern "C" {
#define SHOAL_EXTERN_C_END }
#else
#define SHOAL_EXTERN_C_BEGIN
#define SHOAL_EXTERN_C_END
#endif

#endif
