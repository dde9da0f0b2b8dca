/**
 * @file slcan.c
 * @brief SLCAN device side: line assembly, command execution, frame formatting.
 */
#include "slcan.h"

#define CR 0x0Du
#define LF 0x0Au
#define BEL 0x07u
#define FIXED_REPLY_LEN 5u

static const uint8_t HEX[16] = {'0', '1', '2', '3', '4', '5', '6', '7',
                                '8', '9', 'A', 'B', 'C', 'D', 'E', 'F'};

void slcan_init(slcan_t *s)
{
    s->open = 0u;
    s->bitrate = 8u;
    s->flags = 0u;
}

bool slcan_line_push(slcan_line_t *l, uint8_t c)
{
    if (c == CR) {
        return true;
    }
    if (c == LF) {
        return false;
    }
    if (l->n < SLCAN_LINE_MAX) {
        l->buf[l->n] = (char)c;
        l->n++;
    } else {
        l->overflow = true;
    }
    return false;
}

void slcan_line_clear(slcan_line_t *l)
{
    l->n = 0u;
    l->overflow = false;
}

/* One hex digit (either case), or -1. */
static int hex_digit(char c)
{
    if ((c >= '0') && (c <= '9')) {
        return c - '0';
    }
    if ((c >= 'A') && (c <= 'F')) {
        return (c - 'A') + 10;
    }
    if ((c >= 'a') && (c <= 'f')) {
        return (c - 'a') + 10;
    }
    return -1;
}

/* n hex digits from text into *v; -1 if one is not a digit. */
static int hex_field(const char *text, uint32_t n, uint32_t *v)
{
    uint32_t acc = 0u;
    uint32_t i;

    for (i = 0u; i < n; i++) {
        const int d = hex_digit(text[i]);
        if (d < 0) {
            return -1;
        }
        acc = (acc << 4) | (uint32_t)d;
    }
    *v = acc;
    return 0;
}

/* t/T/r/R line -> frame; 0 ok, -1 malformed. */
static int parse_frame(const slcan_line_t *l, slcan_frame_t *f)
{
    const char kind = l->buf[0];
    const uint32_t id_digits = ((kind == 'T') || (kind == 'R')) ? (uint32_t)8u : (uint32_t)3u;
    uint32_t id;
    uint32_t len;
    uint32_t byte;
    uint32_t i;

    f->is_extended = (id_digits == 8u);
    f->is_remote = (kind == 'r') || (kind == 'R');
    if (l->n < (2u + id_digits)) {
        return -1;
    }
    if ((hex_field(&l->buf[1], id_digits, &id) != 0) ||
        (hex_field(&l->buf[1u + id_digits], 1u, &len) != 0)) {
        return -1;
    }
    if ((len > 8u) || (id > (f->is_extended ? 0x1FFFFFFFu : 0x7FFu))) {
        return -1;
    }
    if (l->n != (2u + id_digits + (f->is_remote ? 0u : (2u * len)))) {
        return -1;
    }
    f->id = id;
    f->len = (uint8_t)len;
    for (i = 0u; i < 8u; i++) {
        f->data[i] = 0u;
    }
    if (!f->is_remote) {
        for (i = 0u; i < len; i++) {
            if (hex_field(&l->buf[2u + id_digits + (2u * i)], 2u, &byte) != 0) {
                return -1;
            }
            f->data[i] = (uint8_t)byte;
        }
    }
    return 0;
}

/* A fixed answer (V's, N's) into reply. */
static void fixed_reply(const uint8_t text[FIXED_REPLY_LEN], uint8_t *reply, uint32_t *reply_len)
{
    uint32_t i;

    for (i = 0u; i < FIXED_REPLY_LEN; i++) {
        reply[i] = text[i];
    }
    *reply_len = FIXED_REPLY_LEN;
}

uint8_t slcan_handle(slcan_t *s, const slcan_line_t *l, slcan_frame_t *frame, uint8_t *reply,
                     uint32_t *reply_len)
{
    const char cmd = (l->n > 0u) ? l->buf[0] : '\0';
    bool ok = false;

    *reply_len = 0u;
    if (l->overflow) {
        ok = false;
    } else if (l->n == 0u) {
        ok = true;
    } else if ((cmd == 'S') && (l->n == 2u) && (l->buf[1] >= '0') && (l->buf[1] <= '8') &&
               (s->open == 0u)) {
        s->bitrate = (uint8_t)(l->buf[1] - '0');
        ok = true;
    } else if (((cmd == 'O') || (cmd == 'L')) && (l->n == 1u) && (s->open == 0u)) {
        s->open = (cmd == 'O') ? 1u : 2u;
        ok = true;
    } else if ((cmd == 'C') && (l->n == 1u) && (s->open != 0u)) {
        s->open = 0u;
        ok = true;
    } else if ((cmd == 'V') && (l->n == 1u)) {
        static const uint8_t version[FIXED_REPLY_LEN] = {'V', '0', '1', '0', '1'}; /* hw 01, sw 01 */
        fixed_reply(version, reply, reply_len);
        ok = true;
    } else if ((cmd == 'N') && (l->n == 1u)) {
        static const uint8_t serial[FIXED_REPLY_LEN] = {'N', 'T', 'L', 'F', 'M'}; /* serial */
        fixed_reply(serial, reply, reply_len);
        ok = true;
    } else if ((cmd == 'F') && (l->n == 1u) && (s->open != 0u)) {
        reply[0] = 'F';
        reply[1] = HEX[s->flags >> 4];
        reply[2] = HEX[s->flags & 0x0Fu];
        *reply_len = 3u;
        s->flags = 0u;
        ok = true;
    } else if (((cmd == 't') || (cmd == 'T') || (cmd == 'r') || (cmd == 'R')) && (s->open == 1u)) {
        if (parse_frame(l, frame) == 0) {
            reply[0] = frame->is_extended ? 'Z' : 'z';
            *reply_len = 1u;
            reply[*reply_len] = CR;
            *reply_len = *reply_len + 1u;
            return SLCAN_TO_BUS;
        }
    } else {
        ok = false; /* unknown, or not allowed in this channel state: BEL */
    }
    reply[*reply_len] = ok ? CR : BEL;
    *reply_len = *reply_len + 1u;
    return SLCAN_REPLY_ONLY;
}

uint32_t slcan_format_frame(uint32_t id, uint8_t len, const uint8_t *data, uint8_t *out)
{
    uint32_t n;
    uint32_t i;

    out[0] = 't';
    out[1] = HEX[(id >> 8) & 0x7u];
    out[2] = HEX[(id >> 4) & 0xFu];
    out[3] = HEX[id & 0xFu];
    out[4] = HEX[len & 0xFu];
    n = 5u;
    for (i = 0u; (i < len) && (i < 8u); i++) {
        out[n] = HEX[data[i] >> 4];
        out[n + 1u] = HEX[data[i] & 0x0Fu];
        n = n + 2u;
    }
    out[n] = CR;
    return n + 1u;
}
