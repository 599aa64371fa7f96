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

/* Benchmark markers: on the AVR a write of an id to GPIOR0 (one `out`
 * instruction, otherwise unused), which the simavr runner watches to time
 * spans in cycles; nothing on a host. */
#define SHOAL_MARK_OPEN_BEGIN 1u      /* a received frame: COBS, CRC, MAC, apply, ack */
#define SHOAL_MARK_OPEN_END 2u
#define SHOAL_MARK_SEAL_BEGIN 3u      /* sealing one outgoing frame: MAC, CRC, COBS */
#define SHOAL_MARK_SEAL_END 4u
#define SHOAL_MARK_TICK_BEGIN 7u      /* one servo frame: failsafe, gait, servo, battery */
#define SHOAL_MARK_TICK_END 8u
#define SHOAL_MARK_AWAKE 9u           /* main loop leaves sleep */
#define SHOAL_MARK_SLEEP 10u          /* main loop goes to sleep */
#define SHOAL_MARK_VERIFY_BEGIN 11u   /* frame_open alone: COBS, CRC, header, MAC */
#define SHOAL_MARK_VERIFY_END 12u
#ifdef __AVR__
#include <avr/io.h>
#define SHOAL_MARK(id) (GPIOR0 = (uint8_t)(id))
#else
#define SHOAL_MARK(id) ((void)0)
#endif

#ifdef __cplusplus
#define SHOAL_EXTERN_C_BEGIN extern "C" {
#define SHOAL_EXTERN_C_END }
#else
#define SHOAL_EXTERN_C_BEGIN
#define SHOAL_EXTERN_C_END
#endif

#endif
