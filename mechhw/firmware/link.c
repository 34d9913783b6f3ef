/* link.c - interrupt-driven UART0 and the receive-side frame parser.
 *
 * RX: the USART_RX ISR stores bytes in a 128-byte ring; link_poll() (main loop)
 * assembles frames. A frame is accepted when its length byte is in range, its
 * last byte is PROTO_SYNC and its CRC matches. After a bad frame whose last byte
 * was not a sync, bytes are dropped until the next sync ("hunting") or until the
 * line has been quiet for PROTO_INTERBYTE_TIMEOUT_MS; a lone sync where a length
 * byte is expected is skipped silently, so the host may prefix a retransmission
 * with 0x7E to resynchronise.
 */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <util/delay.h>
#include "link.h"

#define RX_SIZE 128 /* power of two */
#define TX_SIZE 128 /* power of two */

static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;
static volatile uint8_t rx_overrun;
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail;

uint8_t link_frame[PROTO_MAX_FRAME];
uint8_t link_frame_len;
uint16_t link_rx_errors;

static uint8_t fbuf[PROTO_MAX_FRAME];
static uint8_t fpos, flen, hunting;
static uint32_t last_byte_time;

/* Both UART ISRs re-enable interrupts as soon as their source is quiet, so the
 * step interrupt is never held up behind serial traffic. */
ISR(USART_RX_vect)
{
    /* mask ourselves before sei(): with more bytes waiting in the UART FIFO a nested
     * entry would store them ahead of the byte this one holds */
    UCSR0B &= ~_BV(RXCIE0);
    sei();
    do {
        uint8_t status = UCSR0A;
        uint8_t b = UDR0;
        uint8_t next = (rx_head + 1) & (RX_SIZE - 1);
        if (status & (_BV(FE0) | _BV(DOR0)))
            rx_overrun++;
        if (next == rx_tail) {
            rx_overrun++;
        } else {
            rx_buf[rx_head] = b;
            rx_head = next;
        }
    } while (UCSR0A & _BV(RXC0));
    cli();
    UCSR0B |= _BV(RXCIE0);
}

ISR(USART_UDRE_vect)
{
    UCSR0B &= ~_BV(UDRIE0); /* mask ourselves, then let the step ISR in */
    sei();
    if (tx_head == tx_tail)
        return;
    UDR0 = tx_buf[tx_tail];
    tx_tail = (tx_tail + 1) & (TX_SIZE - 1);
    cli();
    if (tx_head != tx_tail)
        UCSR0B |= _BV(UDRIE0);
}

void link_init(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)(F_CPU / (8UL * PROTO_BAUD) - 1); /* 7: exact for 250000 @ 16 MHz */
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);                /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

uint16_t crc16_ccitt(const uint8_t *p, uint8_t n)
{
    /* byte-wise form of the MSB-first CRC with polynomial 0x1021 */
    uint16_t crc = PROTO_CRC_INIT;
    while (n--) {
        uint8_t x = (uint8_t)(crc >> 8) ^ *p++;
        x ^= x >> 4;
        crc = (crc << 8) ^ ((uint16_t)x << 12) ^ ((uint16_t)x << 5) ^ x;
    }
    return crc;
}

uint8_t link_rx_pending(void)
{
    return rx_head != rx_tail;
}

uint8_t link_poll(uint32_t now)
{
    if (rx_overrun) {
        uint8_t sreg = SREG;
        cli();
        link_rx_errors += rx_overrun;
        rx_overrun = 0;
        SREG = sreg;
        fpos = 0;
        hunting = 1;
        return LINK_BAD;
    }
    /* The host sends one request and waits for the answer, so a quiet line means the
     * next byte starts a frame: drop a partial frame, and stop hunting for a sync byte
     * (0x7E occurs inside data too; hunting into a resent frame would find it there). */
    if ((fpos || hunting) && (now - last_byte_time) > (PROTO_TICK_HZ / 1000UL) * PROTO_INTERBYTE_TIMEOUT_MS) {
        hunting = 0;
        if (fpos) {
            fpos = 0;
            link_rx_errors++;
            return LINK_BAD;
        }
    }
    while (rx_head != rx_tail) {
        uint8_t b = rx_buf[rx_tail];
        rx_tail = (rx_tail + 1) & (RX_SIZE - 1);
        last_byte_time = now;
        if (fpos == 0) {
            if (b == PROTO_SYNC) {
                hunting = 0;
                continue;
            }
            if (hunting)
                continue;
            if (b < PROTO_MIN_FRAME || b > PROTO_MAX_FRAME) {
                link_rx_errors++;
                hunting = 1;
                return LINK_BAD;
            }
            flen = b;
            fbuf[0] = b;
            fpos = 1;
            continue;
        }
        fbuf[fpos++] = b;
        if (fpos < flen)
            continue;
        fpos = 0;
        uint16_t crc = crc16_ccitt(fbuf, flen - 3);
        uint16_t got = fbuf[flen - 3] | ((uint16_t)fbuf[flen - 2] << 8);
        if (b != PROTO_SYNC || crc != got) {
            link_rx_errors++;
            hunting = (b != PROTO_SYNC);
            return LINK_BAD;
        }
        for (uint8_t i = 0; i < flen; i++)
            link_frame[i] = fbuf[i];
        link_frame_len = flen;
        return LINK_FRAME;
    }
    return LINK_NONE;
}

void link_write(const uint8_t *p, uint8_t n)
{
    while (n--) {
        uint8_t next = (tx_head + 1) & (TX_SIZE - 1);
        while (next == tx_tail)
            ; /* UDRE ISR drains */
        tx_buf[tx_head] = *p++;
        uint8_t sreg = SREG;
        cli();
        tx_head = next;
        UCSR0B |= _BV(UDRIE0);
        SREG = sreg;
    }
}

void link_send_frame(uint8_t seq, const uint8_t *payload, uint8_t n, uint8_t *copy_out)
{
    uint8_t f[PROTO_MAX_FRAME];
    uint8_t len = n + 5;
    f[0] = len;
    f[1] = seq;
    for (uint8_t i = 0; i < n; i++)
        f[2 + i] = payload[i];
    uint16_t crc = crc16_ccitt(f, n + 2);
    f[n + 2] = crc & 0xFF;
    f[n + 3] = crc >> 8;
    f[n + 4] = PROTO_SYNC;
    if (copy_out)
        for (uint8_t i = 0; i < len; i++)
            copy_out[i] = f[i];
    link_write(f, len);
}

void link_flush_tx(void)
{
    while (tx_head != tx_tail)
        ;
    while (!(UCSR0A & _BV(UDRE0)))
        ;
    /* the shift register still holds the last byte: one byte time is 40 us */
    _delay_us(100);
}
