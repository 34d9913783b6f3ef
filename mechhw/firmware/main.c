/* main.c - command dispatch, host watchdog and the idle loop of the stepper controller.
 *
 * Requests are handled one at a time in the order received. The response to the
 * last executed request is cached with its seq: a frame carrying that same seq
 * again (a host retransmission) is answered with the cached bytes and NOT
 * executed a second time.
 */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include "board.h"
#include "protocol.h"
#include "link.h"
#include "stepgen.h"

#define TICKS_PER_MS (PROTO_TICK_HZ / 1000UL)

static uint8_t reset_cause __attribute__((section(".noinit")));
static uint8_t session;
static uint8_t enabled, wd_tripped, estopped;
static uint32_t watchdog_ticks = PROTO_WATCHDOG_DEFAULT_MS * TICKS_PER_MS;
static uint32_t last_frame_time;
static uint16_t frames_rx;
volatile uint32_t loop_count; /* main loop passes (wake-ups), for profiling */

static uint8_t cache[PROTO_MAX_FRAME];
static uint8_t cache_len, cache_seq, cache_valid, last_seq;

/* Runs before main (and before the C runtime clears .bss): keep the reset cause
 * and switch the AVR watchdog off, since it stays armed across a watchdog reset. */
void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void)
{
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = v;
    p[1] = v >> 8;
}

static void put_u32(uint8_t *p, uint32_t v)
{
    p[0] = v;
    p[1] = v >> 8;
    p[2] = v >> 16;
    p[3] = v >> 24;
}

static uint16_t get_u16(const uint8_t *p)
{
    return p[0] | ((uint16_t)p[1] << 8);
}

static uint32_t get_u32(const uint8_t *p)
{
    return p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void driver_enable(uint8_t on)
{
    if (on) {
        PORTD &= ~_BV(BOARD_EN_BIT);
    } else {
        sg_flush();
        PORTD |= _BV(BOARD_EN_BIT);
    }
    enabled = on;
}

static uint8_t flags(void)
{
    uint8_t f = 0;
    if (enabled)
        f |= PROTO_FLAG_ENABLED;
    if (sg_busy())
        f |= PROTO_FLAG_MOVING;
    if (sg_homed)
        f |= PROTO_FLAG_HOMED;
    if (wd_tripped)
        f |= PROTO_FLAG_WATCHDOG;
    if (sg_homing())
        f |= PROTO_FLAG_HOMING;
    if (estopped)
        f |= PROTO_FLAG_ESTOP;
    if (sg_home_failed)
        f |= PROTO_FLAG_HOME_FAILED;
    if (sg_index_active())
        f |= PROTO_FLAG_INDEX;
    return f;
}

static void respond(uint8_t seq, uint8_t code, const uint8_t *data, uint8_t n)
{
    uint8_t p[PROTO_MAX_FRAME - 5];
    p[0] = code;
    p[1] = session;
    for (uint8_t i = 0; i < n; i++)
        p[2 + i] = data[i];
    link_send_frame(seq, p, n + 2, cache);
    cache_len = n + 7;
    cache_seq = seq;
    cache_valid = 1;
}

static void send_nak(void)
{
    uint8_t p[2] = {PROTO_RSP_NAK, session};
    link_send_frame(last_seq, p, 2, 0);
}

static void reboot(void)
{
    link_flush_tx();
    cli();
    wdt_enable(WDTO_15MS);
    for (;;)
        ;
}

static void handle(uint8_t seq, const uint8_t *a, uint8_t n)
{
    uint8_t out[24];
    uint8_t cmd = a[0];
    a++;
    n--;
#define NEED(k)                                              \
    do {                                                     \
        if (n != (k)) {                                      \
            respond(seq, PROTO_RSP_ERR_LENGTH, 0, 0);        \
            return;                                          \
        }                                                    \
    } while (0)
    switch (cmd) {
    case PROTO_CMD_IDENTIFY:
        NEED(0);
        out[0] = PROTO_VERSION;
        out[1] = PROTO_FW_MAJOR;
        out[2] = PROTO_FW_MINOR;
        put_u32(out + 3, PROTO_TICK_HZ);
        out[7] = PROTO_QUEUE_SIZE;
        put_u32(out + 8, PROTO_BAUD);
        out[12] = reset_cause;
        put_u32(out + 13, clock_now());
        put_u16(out + 17, frames_rx);
        respond(seq, PROTO_RSP_OK, out, 19);
        return;
    case PROTO_CMD_CONNECT:
        NEED(1);
        if (a[0] == 0) {
            respond(seq, PROTO_RSP_ERR_ARG, 0, 0);
            return;
        }
        session = a[0];
        respond(seq, PROTO_RSP_OK, 0, 0);
        return;
    case PROTO_CMD_STATUS: {
        NEED(0);
        int32_t pos;
        uint32_t clk;
        sg_snapshot(&pos, &clk);
        out[0] = flags();
        out[1] = sg_queue_free();
        put_u32(out + 2, (uint32_t)pos);
        put_u32(out + 6, clk);
        put_u16(out + 10, sg_missed());
        put_u16(out + 12, sg_underruns());
        put_u16(out + 14, link_rx_errors);
        respond(seq, PROTO_RSP_OK, out, 16);
        return;
    }
    case PROTO_CMD_ENABLE:
        NEED(1);
        if (a[0]) {
            wd_tripped = 0;
            estopped = 0;
        }
        driver_enable(a[0] != 0);
        respond(seq, PROTO_RSP_OK, 0, 0);
        return;
    case PROTO_CMD_QUEUE_STEP: {
        /* 1..PROTO_SEGMENTS_PER_FRAME segments of 9 bytes, checked first and queued all or
         * none, so a refused frame leaves the queue as it was (a retry cannot double them) */
        uint8_t k = n / 9;
        if (n == 0 || n != k * 9 || k > PROTO_SEGMENTS_PER_FRAME) {
            respond(seq, PROTO_RSP_ERR_LENGTH, 0, 0);
            return;
        }
        if (!enabled || sg_homing()) {
            respond(seq, PROTO_RSP_ERR_STATE, 0, 0);
            return;
        }
        for (const uint8_t *s = a; s < a + n; s += 9) {
            uint32_t interval = get_u32(s + 1);
            uint16_t count = get_u16(s + 5);
            int16_t add = (int16_t)get_u16(s + 7);
            int64_t last = (int64_t)interval + (int64_t)add * (int64_t)(count - 1);
            if (count == 0 || s[0] > 1 || interval < PROTO_MIN_INTERVAL || interval > 0x7FFFFFFFUL ||
                last < PROTO_MIN_INTERVAL || last > 0x7FFFFFFFL) {
                respond(seq, PROTO_RSP_ERR_ARG, 0, 0);
                return;
            }
        }
        /* the step ISR only frees entries meanwhile: k free now stays k free */
        if (sg_queue_free() < k) {
            respond(seq, PROTO_RSP_ERR_QUEUE_FULL, 0, 0);
            return;
        }
        for (const uint8_t *s = a; s < a + n; s += 9)
            sg_push_step(s[0], get_u32(s + 1), get_u16(s + 5), (int16_t)get_u16(s + 7));
        out[0] = sg_queue_free();
        respond(seq, PROTO_RSP_OK, out, 1);
        return;
    }
    case PROTO_CMD_SET_CLOCK:
        NEED(4);
        if (!enabled || sg_homing()) {
            respond(seq, PROTO_RSP_ERR_STATE, 0, 0);
            return;
        }
        if (!sg_push_clock(get_u32(a))) {
            respond(seq, PROTO_RSP_ERR_QUEUE_FULL, 0, 0);
            return;
        }
        out[0] = sg_queue_free();
        respond(seq, PROTO_RSP_OK, out, 1);
        return;
    case PROTO_CMD_HOME: {
        NEED(9);
        uint32_t interval = get_u32(a + 1);
        uint32_t max_steps = get_u32(a + 5);
        if (!enabled || sg_busy()) {
            respond(seq, PROTO_RSP_ERR_STATE, 0, 0);
            return;
        }
        if (a[0] > 1 || interval < PROTO_MIN_INTERVAL || max_steps == 0) {
            respond(seq, PROTO_RSP_ERR_ARG, 0, 0);
            return;
        }
        sg_home(a[0], interval, max_steps);
        respond(seq, PROTO_RSP_OK, 0, 0);
        return;
    }
    case PROTO_CMD_ESTOP:
        NEED(0);
        driver_enable(0);
        estopped = 1;
        respond(seq, PROTO_RSP_OK, 0, 0);
        return;
    case PROTO_CMD_STOP:
        NEED(0);
        sg_flush();
        respond(seq, PROTO_RSP_OK, 0, 0);
        return;
    case PROTO_CMD_SET_WATCHDOG: {
        NEED(2);
        uint16_t ms = get_u16(a);
        if (ms < PROTO_WATCHDOG_MIN_MS || ms > PROTO_WATCHDOG_MAX_MS) {
            respond(seq, PROTO_RSP_ERR_ARG, 0, 0);
            return;
        }
        watchdog_ticks = (uint32_t)ms * TICKS_PER_MS;
        respond(seq, PROTO_RSP_OK, 0, 0);
        return;
    }
    case PROTO_CMD_SET_POSITION:
        NEED(4);
        if (sg_busy()) {
            respond(seq, PROTO_RSP_ERR_STATE, 0, 0);
            return;
        }
        sg_set_position((int32_t)get_u32(a));
        respond(seq, PROTO_RSP_OK, 0, 0);
        return;
    case PROTO_CMD_RESET:
        NEED(0);
        driver_enable(0);
        respond(seq, PROTO_RSP_OK, 0, 0);
        reboot();
        return;
    default:
        respond(seq, PROTO_RSP_ERR_UNKNOWN, 0, 0);
        return;
    }
#undef NEED
}

int main(void)
{
    DDRB |= _BV(BOARD_LED_BIT);
    stepgen_init();
    link_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    wdt_enable(WDTO_250MS); /* firmware hang -> reset (the host sees a fresh boot) */
    sei();
    last_frame_time = clock_now();
    for (;;) {
        loop_count++;
        wdt_reset();
        uint32_t now = clock_now();
        uint8_t r = link_poll(now);
        if (r == LINK_FRAME) {
            uint8_t seq = link_frame[1];
            last_frame_time = now;
            frames_rx++;
            if (cache_valid && seq == cache_seq) {
                link_write(cache, cache_len); /* duplicate: answer again, do not execute */
            } else {
                last_seq = seq;
                handle(seq, link_frame + 2, link_frame_len - 5);
            }
        } else if (r == LINK_BAD) {
            send_nak();
        }
        sg_kick();
        if (enabled && (now - last_frame_time) > watchdog_ticks) {
            driver_enable(0);
            wd_tripped = 1;
        }
        if (wd_tripped || estopped)
            PORTB |= _BV(BOARD_LED_BIT);
        else
            PORTB &= ~_BV(BOARD_LED_BIT);
        cli();
        if (!link_rx_pending()) {
            sleep_enable();
            sei();
            sleep_cpu(); /* woken by UART, Timer1 overflow (<= 4.1 ms) or steps */
            sleep_disable();
        }
        sei();
    }
}
