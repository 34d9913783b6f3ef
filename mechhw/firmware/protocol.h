/* protocol.h - wire protocol of the mechhw stepper controller.
 *
 * Mirrored by mechhw/firmware/protocol.py; tests/firmware/test_protocol_tables.py
 * checks that every PROTO_* define here equals the Python constant of the same
 * name (without the prefix) and that neither side has one the other lacks.
 * Full description: docs/stepper-protocol.md.
 *
 * Frame: <len u8><seq u8><payload ...><crc16 lo><crc16 hi><0x7E>
 *   len   = whole frame length in bytes, len byte and sync included (5..64)
 *   crc16 = CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no
 *           final xor) over len, seq and payload.
 * Request payload:  <cmd u8><args ...>
 * Response payload: <code u8><session u8><data ...>, seq = the request's seq.
 * All multi-byte fields little endian.
 */
#ifndef MECHHW_PROTOCOL_H
#define MECHHW_PROTOCOL_H

#define PROTO_VERSION 2
#define PROTO_FW_MAJOR 1
#define PROTO_FW_MINOR 1

#define PROTO_SYNC 0x7E
#define PROTO_MIN_FRAME 5
#define PROTO_MAX_FRAME 64
#define PROTO_CRC_INIT 0xFFFF
#define PROTO_CRC_POLY 0x1021

#define PROTO_TICK_HZ 16000000UL   /* MCU clock: Timer1 at F_CPU, no prescaler */
#define PROTO_BAUD 250000UL        /* 8N1, U2X, UBRR0 = 7: exact at 16 MHz */
#define PROTO_QUEUE_SIZE 96        /* motion queue entries (segments + clock marks) */
#define PROTO_SEGMENTS_PER_FRAME 6 /* QUEUE_STEP carries 1..6 segments (9 bytes each) */
#define PROTO_MIN_INTERVAL 64      /* ticks; shortest accepted step interval (250 kHz) */
#define PROTO_MISS_TICKS 160       /* a step later than this (10 us) counts as missed */
#define PROTO_WATCHDOG_DEFAULT_MS 500
#define PROTO_WATCHDOG_MIN_MS 20
#define PROTO_WATCHDOG_MAX_MS 60000
#define PROTO_INTERBYTE_TIMEOUT_MS 2  /* a partial frame idle this long is dropped, and the
                                         hunt for a sync byte ends: a new frame starts */

/* commands (first payload byte of a request) */
#define PROTO_CMD_IDENTIFY 0x01     /* -> proto u8, fw_major u8, fw_minor u8, tick_hz u32,
                                          queue_size u8, baud u32, reset_cause u8,
                                          clock u32, frames u16 */
#define PROTO_CMD_CONNECT 0x02      /* session u8 (1..255) */
#define PROTO_CMD_STATUS 0x03       /* -> flags u8, queue_free u8, position i32, clock u32,
                                          missed u16, underruns u16, rx_errors u16 */
#define PROTO_CMD_ENABLE 0x04       /* on u8 */
#define PROTO_CMD_QUEUE_STEP 0x05   /* 1..6 x (dir u8, interval u32, count u16, add i16), all or
                                       none -> queue_free u8 */
#define PROTO_CMD_SET_CLOCK 0x06    /* clock u32 (queued) -> queue_free u8 */
#define PROTO_CMD_HOME 0x07         /* dir u8, interval u32, max_steps u32 */
#define PROTO_CMD_ESTOP 0x08
#define PROTO_CMD_STOP 0x09
#define PROTO_CMD_SET_WATCHDOG 0x0A /* ms u16 */
#define PROTO_CMD_SET_POSITION 0x0B /* position i32 (idle only) */
#define PROTO_CMD_RESET 0x0C        /* reboot through the AVR watchdog */

/* response codes (first payload byte of a response) */
#define PROTO_RSP_OK 0x00
#define PROTO_RSP_NAK 0x01          /* frame corrupt; seq = last executed seq */
#define PROTO_RSP_ERR_UNKNOWN 0x02
#define PROTO_RSP_ERR_LENGTH 0x03
#define PROTO_RSP_ERR_ARG 0x04
#define PROTO_RSP_ERR_QUEUE_FULL 0x05
#define PROTO_RSP_ERR_STATE 0x06    /* disabled, homing, moving, tripped ... */

/* status flags */
#define PROTO_FLAG_ENABLED 0x01
#define PROTO_FLAG_MOVING 0x02
#define PROTO_FLAG_HOMED 0x04
#define PROTO_FLAG_WATCHDOG 0x08    /* host watchdog tripped (cleared by ENABLE 1) */
#define PROTO_FLAG_HOMING 0x10
#define PROTO_FLAG_ESTOP 0x20       /* emergency stop latched (cleared by ENABLE 1) */
#define PROTO_FLAG_HOME_FAILED 0x40
#define PROTO_FLAG_INDEX 0x80       /* index sensor active now */

/* queue_step dir byte */
#define PROTO_DIR_POSITIVE 0        /* DIR pin high, position counts up */
#define PROTO_DIR_NEGATIVE 1

#endif
