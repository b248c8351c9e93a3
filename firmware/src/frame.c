/* Framing: the parser follows docs/protocol.md section 2 to the letter. On a CRC failure
 * it drops one byte (the 0xA5) and searches again, and it does not wait for a frame whose
 * length runs past a complete valid frame found further on, so a corrupted length byte
 * can never swallow the commands behind it. */
#include <stdint.h>
#include <string.h>

#include "crc_table.h"

#include "frame.h"

#define BUF_SIZE (FRAME_MAX_PAYLOAD + FRAME_OVERHEAD)

static uint8_t buf[BUF_SIZE];
static uint16_t fill;
static uint32_t rejected;

uint16_t frame_crc(const uint8_t *p, uint16_t n) {
    uint16_t crc = 0xFFFF; /* a table per byte: a quarter of the bitwise loop's cycles */
    while (n--) crc = (uint16_t)(crc << 8) ^ pgm_read_word(&crc_table[(uint8_t)(crc >> 8) ^ *p++]);
    return crc;
}

static bool valid_at(uint16_t i) {
    uint16_t end = i + FRAME_OVERHEAD + buf[i + 2];
    if (end > fill) return false;
    uint16_t crc = (uint16_t)(buf[end - 2] | (buf[end - 1] << 8));
    return frame_crc(buf + i + 2, end - i - 4) == crc;
}

static void drop(uint16_t n) {
    memmove(buf, buf + n, fill - n);
    fill -= n;
}

/* The first position after 0 where a complete, CRC-valid frame starts, or 0. */
static uint16_t later_valid(void) {
    for (uint16_t i = 1; i + FRAME_OVERHEAD <= fill; i++)
        if (buf[i] == 0xA5 && buf[i + 1] == 0x5A && valid_at(i)) return i;
    return 0;
}

void frame_feed(uint8_t byte, frame_handler_t handler) {
    if (fill == BUF_SIZE) drop(1); /* cannot happen: a frame is at most BUF_SIZE */
    buf[fill++] = byte;
    for (;;) {
        if (fill >= 1 && buf[0] != 0xA5) { drop(1); continue; }
        if (fill >= 2 && buf[1] != 0x5A) { drop(1); continue; }
        if (fill < 6) return;
        uint16_t need = FRAME_OVERHEAD + buf[2];
        if (fill < need) {
            uint16_t later = later_valid();
            if (!later) return;
            rejected++;
            drop(later);
            continue;
        }
        if (!valid_at(0)) {
            rejected++;
            drop(1);
            continue;
        }
        handler(buf[3], (uint16_t)(buf[4] | (buf[5] << 8)), buf + 6, buf[2]);
        drop(need);
    }
}

uint32_t frame_rejected(void) { return rejected; }

uint16_t frame_encode(uint8_t *out, uint8_t type, uint16_t seq, uint8_t len) {
    out[0] = 0xA5;
    out[1] = 0x5A;
    out[2] = len;
    out[3] = type;
    out[4] = (uint8_t)seq;
    out[5] = (uint8_t)(seq >> 8);
    uint16_t crc = frame_crc(out + 2, (uint16_t)len + 4);
    out[6 + len] = (uint8_t)crc;
    out[7 + len] = (uint8_t)(crc >> 8);
    return (uint16_t)len + FRAME_OVERHEAD;
}
