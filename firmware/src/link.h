/* The fish's end of the radio link: everything of docs/protocol.md that is not
 * a register. The C counterpart of services/sim/src/firmware.rs, driven the
 * same way: bytes from the UART (link_rx) and the 50 Hz servo frame
 * (link_tick). No clock, no I/O: it reaches the hardware only through the
 * three hooks at the bottom, which the AVR layer (main_avr.c) or a host test
 * provides. */
#ifndef SHOAL_LINK_H
#define SHOAL_LINK_H
#include <stdint.h>
#include "port.h"
#include "frame.h"
#include "gait.h"
#include "sha256.h"
SHOAL_EXTERN_C_BEGIN

/* Hello's firmware version: 0x01xx is this C firmware (the Rust simulated
 * fish says 1). */
#define LINK_FIRMWARE_VERSION 0x0101u
#define LINK_SERVO_RATE_HZ 50u
#define LINK_TICKS_PER_TELEMETRY 5u /* 10 Hz */
#define LINK_FAILSAFE_MS 1000u
#define LINK_FAILSAFE_TICKS ((uint32_t)LINK_FAILSAFE_MS * LINK_SERVO_RATE_HZ / 1000u)
#define LINK_MAX_SAMPLES 10u
/* Messages waiting to be sealed (a MAC costs ~8.5 ms on the AVR; the outbox
 * lets the main loop seal one at a time between servo ticks). */
#define LINK_OUTBOX 4u
#define LINK_OUT_MAX_PAYLOAD (7u + 2u * LINK_MAX_SAMPLES)

/* Message types. */
#define MSG_HEARTBEAT 0u
#define MSG_SET_GAIT 1u
#define MSG_SET_SERVO 2u
#define MSG_ACK 3u
#define MSG_TELEMETRY 4u
#define MSG_HELLO 5u

/* Ack codes. */
#define ACK_OK 0u
#define ACK_OUT_OF_RANGE 1u
#define ACK_UNSUPPORTED 2u
#define ACK_MALFORMED 3u

typedef struct {
    /* Counters; the three the protocol reports travel mod 256. */
    uint16_t crc_errors;     /* framing and CRC, as firmware.rs */
    uint16_t mac_rejects;
    uint16_t replay_rejects;
    uint16_t malformed;      /* header or payload unreadable, not a command */
    uint16_t applied;        /* commands applied (retries count once) */
    uint16_t duplicates;     /* retries acked again without applying */
    uint16_t refused;        /* commands acked with a non-zero code */
    uint16_t tx_dropped;     /* frames the UART queue had no room for */
} link_counters;

typedef struct {
    uint8_t type;
    uint8_t len;
    uint8_t payload[LINK_OUT_MAX_PAYLOAD];
} link_out;

typedef struct {
    hmac_key key;
    uint8_t fish;

    /* receive: bytes since the last delimiter */
    uint8_t rx[FRAME_MAX_ENCODED];
    uint8_t rx_len;
    uint8_t rx_discarding; /* inside an overlong run, already counted */

    /* replay window on ground frames */
    uint64_t ground_last;
    uint8_t ground_any;     /* ground_last is meaningful */
    uint64_t ground_block;  /* persisted ground_last >> 8 */

    /* our own sequence numbers: epoch u32 (the boot counter), index u16 */
    uint32_t epoch;
    uint16_t index;

    /* commands */
    uint8_t last_cmd_id;
    uint8_t any_cmd;

    /* failsafe */
    uint8_t failsafe;
    uint8_t heard;
    uint32_t last_heard_tick;

    /* telemetry */
    int16_t pending[LINK_MAX_SAMPLES];
    uint8_t n_pending;
    uint16_t pending_tick;
    uint8_t battery_40mv;

    /* outbox: a ring of LINK_OUTBOX messages, oldest at out_head */
    link_out out[LINK_OUTBOX];
    uint8_t out_head, out_count;

    gait_gen gait;
    link_counters n;
} link_t;

/* Boot. `epoch` is the boot counter already bumped and stored; `ground_block`
 * the persisted window (0: none, accept the ground's first frame). Queues Hello. */
void link_init(link_t *l, uint8_t fish, const uint8_t key[32], uint32_t epoch,
               uint64_t ground_block);
/* One byte from the UART. Returns 1 if it ended a frame (which was then
 * opened: one MAC computed), 0 otherwise. A frame's answers (Hello, Ack) are
 * queued, not sealed here. */
uint8_t link_rx(link_t *l, uint8_t byte);
/* Room in the outbox for what one received frame may queue (Hello + Ack):
 * feed link_rx only while this is true. */
uint8_t link_rx_ready(const link_t *l);
/* Seal and send the oldest queued message. Returns 1 if there was one. */
uint8_t link_poll(link_t *l);
/* One servo frame: returns the servo angle to command, in 0.1 deg. Every
 * fifth queues a telemetry report (sealed by link_poll). No MAC in here, so a
 * tick always fits its 20 ms. */
int16_t link_tick(link_t *l);
void link_set_battery(link_t *l, uint8_t battery_40mv);

/* ---- hooks the platform provides ---- */
/* Queue a whole frame for the UART; return 0 if there is no room for all of it
 * (the frame is then dropped whole, never sent in part). */
uint8_t link_port_send(const uint8_t *wire, uint8_t n);
/* The boot counter or the ground window moved: store them (asynchronously is
 * fine; a record lost to a power cut only widens the window, see README). */
void link_port_persist(uint32_t epoch, uint64_t ground_block);

SHOAL_EXTERN_C_END
#endif
