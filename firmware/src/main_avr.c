/* The thin AVR layer: registers, interrupts, EEPROM. Everything the protocol
 * and the gait decide lives in the pure modules (link.c, gait.c, ...).
 *
 * ATmega328P at 16 MHz (Arduino Nano):
 *   USART0  9600 8N1 to the APC220 (D0 RX, D1 TX), interrupt-driven rings.
 *   Timer1  fast PWM mode 14, TOP = ICR1 = 39999 at clk/8: 20.000 ms periods,
 *           0.5 us steps; the servo pulse on OC1A = PB1 = D9. Its overflow is
 *           the 50 Hz servo tick: the gait sample computed after overflow k is
 *           loaded by the double-buffered OCR1A at the start of period k+1.
 *   ADC0    A0, battery through a 10k/10k divider, AVcc reference.
 *   EEPROM  boot counter and ground replay window (persist.h), written one
 *           byte per servo tick so that no write ever stalls the loop.
 *   WDT     500 ms: a hung loop reboots (the boot counter moves on);
 *           SHOAL_WATCHDOG=0 leaves it off (old bootloaders). */
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <string.h>

#include "keys.h"
#include "link.h"
#include "persist.h"
#include "shoal_fish.h"

#ifndef F_CPU
#define F_CPU 16000000UL
#endif
#define BAUD 9600UL
#define UBRR_VALUE ((F_CPU / (16UL * BAUD)) - 1) /* 103: 0.2% fast */

/* Servo: 1500 us straight, 10 us per degree of horn angle (a 120 deg servo
 * over 900-2100 us, as the KST DS1509MG), so 2 timer steps per 0.1 deg. The
 * reel's limit is eq. (4) at Phi = 80 deg, 39.87 deg: a validated gait peaks
 * at 39.9 deg after rounding, so the clamp at +-39.9 never cuts a waveform and
 * only guards the reel against a bug. */
#define SERVO_CENTER_COUNTS 3000u
#define SERVO_COUNTS_PER_DD 2
#define SERVO_LIMIT_DD 399
#define TIMER1_TOP 39999u

/* Battery: A0 = Vbat * 10k / (10k + 10k), ADC full scale 1023 = 5.0 V (AVcc),
 * so 1023 = 10.0 V = 250 units of 40 mV. Calibrate BATTERY_FULL_SCALE_40MV for
 * other resistors or a measured AVcc. */
#ifndef BATTERY_FULL_SCALE_40MV
#define BATTERY_FULL_SCALE_40MV 250UL
#endif

/* The watchdog needs a bootloader that survives a watchdog reset (Optiboot,
 * the Nano's current one); the old Nano bootloader loops. WATCHDOG=0 builds
 * without. */
#ifndef SHOAL_WATCHDOG
#define SHOAL_WATCHDOG 1
#endif

#define RING 128u /* both rings: a power of two, indices wrap by masking */

static volatile uint8_t rx_buf[RING];
static volatile uint8_t rx_head, rx_tail;
static volatile uint8_t rx_overruns;
static volatile uint8_t tx_buf[RING];
static volatile uint8_t tx_head, tx_tail;
static volatile uint8_t ticks_owed;

static link_t fish;

/* EEPROM writer: one pending record, written a byte per tick. */
static uint8_t ee_rec[PERSIST_REC_LEN];
static uint8_t ee_slot;   /* slot of the newest record (or being written) */
static uint8_t ee_pos;    /* next byte of ee_rec to write; PERSIST_REC_LEN = idle */
static uint8_t ee_dirty;
static persist_rec ee_want;

static uint16_t battery_filt; /* 16 x the ADC reading, exponentially smoothed */

ISR(USART_RX_vect)
{
    /* A byte with a framing or overrun error (UCSR0A FE0/DOR0) is passed on
     * as it is: the frame it belongs to fails its CRC and is counted there. */
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & (RING - 1u));
    if (next == rx_tail) {
        rx_overruns++; /* the frame it belonged to will fail its CRC */
        return;
    }
    rx_buf[rx_head] = b;
    rx_head = next;
}

ISR(USART_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~(1u << UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) & (RING - 1u));
}

ISR(TIMER1_OVF_vect)
{
    if (ticks_owed != 255u)
        ticks_owed++;
}

uint8_t link_port_send(const uint8_t *wire, uint8_t n)
{
    uint8_t head = tx_head;
    uint8_t free_bytes = (uint8_t)((tx_tail - head - 1u) & (RING - 1u));
    if (n > free_bytes)
        return 0;
    for (uint8_t i = 0; i < n; i++) {
        tx_buf[head] = wire[i];
        head = (uint8_t)((head + 1u) & (RING - 1u));
    }
    tx_head = head; /* one byte store: atomic for the ISR */
    UCSR0B |= (uint8_t)(1u << UDRIE0);
    return 1;
}

void link_port_persist(uint32_t epoch, uint64_t ground_block)
{
    ee_want.fish_epoch = epoch;
    ee_want.ground_block = ground_block;
    ee_dirty = 1;
}

/* One byte of EEPROM per call, never waiting: a byte takes 3.4 ms to write,
 * a whole record 11 ticks. Requests that arrive meanwhile coalesce (only the
 * newest values matter: both fields only grow). */
static void ee_poll(void)
{
    if (ee_pos >= PERSIST_REC_LEN) {
        if (!ee_dirty)
            return;
        ee_dirty = 0;
        persist_encode(&ee_want, ee_rec);
        ee_slot = (uint8_t)((ee_slot + 1u) % PERSIST_SLOTS);
        ee_pos = 0;
    }
    if (!eeprom_is_ready())
        return;
    /* update = read, and write only if the byte differs: less wear */
    eeprom_update_byte((uint8_t *)(uintptr_t)(persist_slot_addr(ee_slot) + ee_pos), ee_rec[ee_pos]);
    ee_pos++;
}

static void boot_eeprom(uint8_t *fish_id, uint8_t key[32], uint32_t *epoch, uint64_t *ground_block)
{
    uint8_t buf[PROV_LEN];
    eeprom_read_block(buf, (const void *)(uintptr_t)PROV_ADDR, PROV_LEN);
    if (!prov_decode(buf, fish_id, key)) {
        *fish_id = keys_compiled_fish();
        keys_compiled_key(key);
    }
    memset(buf, 0, sizeof buf);

    persist_rec newest = {0, 0}, r;
    uint8_t found = 0, newest_slot = PERSIST_SLOTS - 1u;
    for (uint8_t s = 0; s < PERSIST_SLOTS; s++) {
        uint8_t rec[PERSIST_REC_LEN];
        eeprom_read_block(rec, (const void *)(uintptr_t)persist_slot_addr(s), PERSIST_REC_LEN);
        if (persist_decode(rec, &r) && (!found || persist_newer(&r, &newest))) {
            newest = r;
            newest_slot = s;
            found = 1;
        }
    }
    /* Bump the boot counter and store it before the first frame goes out, so
     * no two boots ever number frames alike. This one write may block (~37 ms);
     * nothing runs yet. */
    newest.fish_epoch = newest.fish_epoch == 0xFFFFFFFFu ? newest.fish_epoch : newest.fish_epoch + 1u;
    ee_slot = (uint8_t)((newest_slot + 1u) % PERSIST_SLOTS);
    persist_encode(&newest, ee_rec);
    eeprom_update_block(ee_rec, (void *)(uintptr_t)persist_slot_addr(ee_slot), PERSIST_REC_LEN);
    ee_pos = PERSIST_REC_LEN;
    *epoch = newest.fish_epoch;
    *ground_block = newest.ground_block;
}

static void battery_sample(void)
{
    if (ADCSRA & (1u << ADSC))
        return; /* still converting (13 ADC clocks = 104 us; never, at 50 Hz) */
    uint16_t adc = ADC;
    if (battery_filt == 0)
        battery_filt = (uint16_t)(adc << 4);
    else
        battery_filt = (uint16_t)(battery_filt - (battery_filt >> 3) + (adc << 1));
    uint32_t v = ((uint32_t)battery_filt * BATTERY_FULL_SCALE_40MV + 8u * 1023u) / (16u * 1023u);
    link_set_battery(&fish, v > 255u ? 255u : (uint8_t)v);
    ADCSRA |= (uint8_t)(1u << ADSC);
}

static void servo_write(int16_t dd)
{
    if (dd > SERVO_LIMIT_DD)
        dd = SERVO_LIMIT_DD;
    if (dd < -SERVO_LIMIT_DD)
        dd = -SERVO_LIMIT_DD;
    OCR1A = (uint16_t)((int16_t)SERVO_CENTER_COUNTS + SERVO_COUNTS_PER_DD * dd);
}

void shoal_setup(void)
{
    uint8_t id, key[32];
    uint32_t epoch;
    uint64_t ground_block;

    MCUSR = 0;
    wdt_disable();
    cli();

    /* Servo first: a steady straight pulse from the earliest moment. */
    /* TOP and the compare value first, the clock last: started with TOP
     * still 0 the timer would overflow every count (simavr, which computes
     * the period when the clock starts, then storms the overflow vector). */
    DDRB |= (uint8_t)(1u << PB1);
    TCCR1B = 0;
    ICR1 = TIMER1_TOP;
    OCR1A = SERVO_CENTER_COUNTS;
    TCCR1A = (uint8_t)((1u << COM1A1) | (1u << WGM11));
    TIFR1 = (uint8_t)(1u << TOV1);
    TIMSK1 = (uint8_t)(1u << TOIE1);
    TCCR1B = (uint8_t)((1u << WGM13) | (1u << WGM12) | (1u << CS11));

    UBRR0H = (uint8_t)(UBRR_VALUE >> 8);
    UBRR0L = (uint8_t)UBRR_VALUE;
    UCSR0A = 0;
    UCSR0C = (uint8_t)((1u << UCSZ01) | (1u << UCSZ00)); /* 8N1 */
    UCSR0B = (uint8_t)((1u << RXEN0) | (1u << TXEN0) | (1u << RXCIE0));

    ADMUX = (uint8_t)(1u << REFS0); /* AVcc, ADC0 */
    DIDR0 = (uint8_t)(1u << ADC0D);
    ADCSRA = (uint8_t)((1u << ADEN) | (1u << ADPS2) | (1u << ADPS1) | (1u << ADPS0) | (1u << ADSC));

    boot_eeprom(&id, key, &epoch, &ground_block);
    link_init(&fish, id, key, epoch, ground_block); /* queues Hello */
    memset(key, 0, sizeof key);

    set_sleep_mode(SLEEP_MODE_IDLE);
#if SHOAL_WATCHDOG
    wdt_enable(WDTO_500MS);
#endif
    sei();
}

/* One MAC (~7 ms) per servo period at most: the slot is opened by each
 * tick and used by opening one received frame or sealing one queued frame.
 * So every 20 ms period keeps more than half its time idle, and a due tick
 * never waits behind more than one MAC: its OCR1A write lands in time. At the
 * default rates a second needs ~20 MACs (10 telemetry, 4 heartbeats heard,
 * commands and their acks) of the 50 slots. */
static uint8_t mac_slot;

/* A MAC takes at most ~111k cycles = 7.0 ms = 14,000 Timer1 counts (measured in
 * simavr, BENCHMARKS-firmware.md). One is started only early enough in the
 * period to end before the next overflow, with 1 ms to spare: a MAC never
 * spills into the next period, never delays its tick. */
#define MAC_COUNTS 14000u
#define MAC_LATEST_START (TIMER1_TOP + 1u - MAC_COUNTS - 2000u)

static uint8_t mac_may_start(void)
{
    return TCNT1 < MAC_LATEST_START;
}

/* One pass: servo ticks first (they are due at a fixed time), then the MAC
 * slot, then sleep until the next interrupt. */
void shoal_loop_once(void)
{
    SHOAL_MARK(SHOAL_MARK_AWAKE);
    wdt_reset();
    while (ticks_owed) {
        SHOAL_MARK(SHOAL_MARK_TICK_BEGIN);
        cli();
        ticks_owed--;
        sei();
        servo_write(link_tick(&fish));
        battery_sample();
        ee_poll();
        mac_slot = 1;
        SHOAL_MARK(SHOAL_MARK_TICK_END);
    }
    if (mac_slot && !mac_may_start())
        mac_slot = 0; /* too late in this period: the next tick reopens it */
    if (mac_slot) {
        uint8_t used = 0;
        /* Listen first (a command waits for no telemetry), unless the outbox
         * is backing up; a frame is opened only if its answers fit. */
        if (fish.out_count < LINK_OUTBOX - 1u) {
            while (rx_tail != rx_head && !ticks_owed && link_rx_ready(&fish)) {
                uint8_t b = rx_buf[rx_tail];
                rx_tail = (uint8_t)((rx_tail + 1u) & (RING - 1u));
                if (link_rx(&fish, b)) {
                    used = 1;
                    break;
                }
            }
        }
        if (!used && !ticks_owed)
            used = link_poll(&fish);
        if (used)
            mac_slot = 0;
    }
    cli();
    /* Sleep unless a tick is due, or the slot is open and there is work for
     * it. Bytes left in the ring wait for the next slot (the ring holds 133 ms
     * of line at 9600 baud; a slot comes every 20 ms). */
    if (!ticks_owed && !(mac_slot && (fish.out_count != 0 || rx_tail != rx_head))) {
        SHOAL_MARK(SHOAL_MARK_SLEEP);
        sleep_enable();
        sei(); /* the instruction after sei runs before any interrupt: no lost wake-up */
        sleep_cpu();
        sleep_disable();
    } else {
        sei();
    }
}

#ifndef ARDUINO
int main(void)
{
    shoal_setup();
    for (;;)
        shoal_loop_once();
}
#endif
