/**
 * @file slcan.h
 * @brief SLCAN (Lawicel CAN232/CANUSB ASCII protocol) device side: lines in, replies out.
 *
 * Hardware-free: slcan_line_push assembles bytes into CR-terminated lines,
 * slcan_handle executes one line (channel commands, or a frame for the bus)
 * and writes the reply, slcan_format_frame turns a frame from the bus into a
 * `t`/`T` line. The commands are those python-can's slcan interface sends
 * and the usual status queries:
 *
 * | line            | when             | reply                  |
 * |-----------------|------------------|------------------------|
 * | (empty)         | any              | CR                     |
 * | `S0`..`S8`      | closed           | CR (bit rate noted)    |
 * | `O`, `L`        | closed           | CR (open; L: listen)   |
 * | `C`             | open             | CR (closed)            |
 * | `V`             | any              | `V0101` CR             |
 * | `N`             | any              | `NTLFM` CR             |
 * | `F`             | open             | `Fxx` CR, flags cleared|
 * | `tiiil...`      | open (not L)     | `z` CR, frame out      |
 * | `Tiiiiiiiil...` | open (not L)     | `Z` CR, frame out      |
 * | `riiil`, `R...` | open (not L)     | `z`/`Z` CR, remote     |
 * | anything else, or a command in the wrong state | | BEL   |
 */
#ifndef SLCAN_H
#define SLCAN_H

#include <stdbool.h>
#include <stdint.h>

#define SLCAN_LINE_MAX 32u  /**< longest accepted line without its CR (`T` frame: 26) */
#define SLCAN_REPLY_MAX 8u  /**< longest reply, CR included */
#define SLCAN_FRAME_TEXT 27u /**< `t` + 3 + 1 + 16 + CR; a `T` line is 5 longer, not sent */

#define SLCAN_FLAG_RX_OVERRUN 0x08u /**< F status bit 3: data overrun */

/** A classic CAN frame as SLCAN carries it. */
typedef struct {
    uint32_t id;
    bool is_extended;
    bool is_remote;
    uint8_t len;
    uint8_t data[8];
} slcan_frame_t;

/** Channel state. */
typedef struct {
    uint8_t open;    /**< 0 closed, 1 open, 2 open listen-only */
    uint8_t bitrate; /**< last S code, 0..8 (8: 1 Mbit/s, the default) */
    uint8_t flags;   /**< F status flags, cleared when read */
} slcan_t;

/** Line assembler. */
typedef struct {
    char buf[SLCAN_LINE_MAX];
    uint32_t n;
    bool overflow; /**< the current line was too long: it is answered with BEL */
} slcan_line_t;

/** What slcan_handle made of a line. */
#define SLCAN_REPLY_ONLY 0u /**< a command (or an error): send the reply */
#define SLCAN_TO_BUS 1u     /**< a frame for the bus in *frame; send the reply too */

void slcan_init(slcan_t *s);

/** Add one received byte; true when buf/n hold a complete line (CR seen; LF is ignored). */
bool slcan_line_push(slcan_line_t *l, uint8_t c);

/** Forget the line just handled (call after slcan_line_push returned true). */
void slcan_line_clear(slcan_line_t *l);

/**
 * @brief Execute one line.
 * @param[out] frame      the frame to put on the bus (SLCAN_TO_BUS)
 * @param[out] reply      SLCAN_REPLY_MAX bytes
 * @param[out] reply_len  bytes written to reply
 * @return SLCAN_REPLY_ONLY or SLCAN_TO_BUS
 */
uint8_t slcan_handle(slcan_t *s, const slcan_line_t *l, slcan_frame_t *frame, uint8_t *reply,
                     uint32_t *reply_len);

/**
 * @brief Format an 11-bit data frame as a `t` line (CR included).
 * @param[out] out  SLCAN_FRAME_TEXT bytes
 * @return bytes written
 */
uint32_t slcan_format_frame(uint32_t id, uint8_t len, const uint8_t *data, uint8_t *out);

#endif /* SLCAN_H */
