/* Framing: the parser follows docs/protocol.md section 2 in one pass over the bytes.
 *
 * Every sync pair starts a candidate frame whose CRC is computed as its bytes arrive, so no
 * byte is ever parsed twice and the work per byte is a CRC step per open candidate (at most
 * 1 + YOUNGER): valid frames back to back at the full baud rate are parsed as fast as they
 * arrive, and no input can stall the main loop.
 * That is the spec's rule in other words: a candidate that fails its CRC is dropped and the
 * ones that started inside it go on (the "discard one byte and search again"), and when a
 * candidate completes valid, the older ones still waiting are rejected (a corrupted length
 * byte never swallows the commands behind it). Only the last HISTORY bytes are kept: enough
 * for the payload of any command; a longer frame is counted to its end and CRC-checked all
 * the same, so it can be refused with NAK BAD_LENGTH. */
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "crc_table.h"

#include "frame.h"

#define YOUNGER 2   /* candidates open inside the oldest; one more sync pair evicts it */
#define HISTORY 64U /* a power of two, above the longest frame whose payload is kept */
_Static_assert(HISTORY >= FRAME_OVERHEAD + FRAME_MAX_KEPT, "history too short");

typedef struct {
    uint16_t left; /* once the header is in: payload and CRC bytes still to come */
    uint16_t crc;  /* over len, type, seq and payload so far */
    uint16_t seq;
    uint8_t header; /* header bytes received after the sync pair (len, type, seq: 4) */
    uint8_t len, type, crc_low;
} candidate_t;

/* The oldest open candidate has a fixed address (the compiler reaches its fields directly):
 * with valid frames back to back it is the only one, and it sees every byte. */
static candidate_t oldest;
static uint8_t any_open;
static candidate_t younger[YOUNGER]; /* begun at a sync pair inside the oldest, oldest first */
static uint8_t n_younger;
static uint8_t history[HISTORY];
static uint8_t head; /* where the next byte goes */
static uint8_t previous;
static uint32_t rejected;
static uint8_t payload[FRAME_MAX_KEPT];

uint16_t frame_crc(const uint8_t *p, uint16_t n) {
    uint16_t crc = 0xFFFF; /* a table per byte: a quarter of the bitwise loop's cycles */
    while (n--) crc = (uint16_t)(crc << 8) ^ pgm_read_word(&crc_table[(uint8_t)(crc >> 8) ^ *p++]);
    return crc;
}

static inline uint16_t crc_step(uint16_t crc, uint8_t b) {
    return (uint16_t)(crc << 8) ^ pgm_read_word(&crc_table[(uint8_t)(crc >> 8) ^ b]);
}

/* The CRC over the last n bytes received (the payload of a frame short enough to be kept). */
static uint16_t crc_of_history(uint16_t crc, uint8_t n) {
    uint8_t i = (uint8_t)(head - 2 - n); /* the payload ends just before the two CRC bytes */
    while (n--) crc = crc_step(crc, history[i++ & (HISTORY - 1)]);
    return crc;
}

/* One more byte of candidate c; 1 when it is complete and valid, -1 complete and not.
 * A payload byte costs a count only: the CRC of a kept payload is taken from the history
 * when it is complete (a longer payload's, byte by byte as it arrives). */
static inline __attribute__((always_inline)) int8_t advance(candidate_t *c, uint8_t b) {
    if (c->header == 4) {
        uint16_t left = --c->left;
        if (left >= 2) {
            if (c->len > FRAME_MAX_KEPT) c->crc = crc_step(c->crc, b);
            return 0;
        }
        if (left == 1) {
            c->crc_low = b;
            return 0;
        }
        uint16_t crc = c->len <= FRAME_MAX_KEPT ? crc_of_history(c->crc, c->len) : c->crc;
        return crc == (uint16_t)(c->crc_low | (b << 8)) ? 1 : -1;
    }
    c->crc = crc_step(c->crc, b);
    switch (c->header++) {
    case 0: c->len = b; c->left = (uint16_t)b + 2; break;
    case 1: c->type = b; break;
    case 2: c->seq = b; break;
    default: c->seq |= (uint16_t)b << 8; break;
    }
    return 0;
}

static void forget_younger(uint8_t i) {
    memmove(younger + i, younger + i + 1, (n_younger - i - 1) * sizeof younger[0]);
    n_younger--;
}

/* The oldest candidate is gone: the next one, if any, takes its place. */
static void promote(void) {
    any_open = n_younger != 0;
    if (any_open) {
        oldest = younger[0];
        forget_younger(0);
    }
}

static void deliver(const candidate_t *c, frame_handler_t handler) {
    if (c->len <= FRAME_MAX_KEPT) { /* its payload ends just before the two CRC bytes */
        uint8_t from = (uint8_t)(head - 2 - c->len);
        for (uint8_t i = 0; i < c->len; i++) payload[i] = history[(uint8_t)(from + i) & (HISTORY - 1)];
    }
    any_open = 0; /* the younger ones began inside this frame: its own bytes */
    n_younger = 0;
    previous = 0; /* and no sync pair spans its end */
    handler(c->type, c->seq, payload, c->len);
}

/* The younger candidates' byte: rare (a sync pair inside an open frame), so not fast. */
static bool feed_younger(uint8_t byte, frame_handler_t handler) {
    for (uint8_t i = 0; i < n_younger; i++) {
        int8_t done = advance(&younger[i], byte);
        if (done < 0) {
            rejected++;
            forget_younger(i--);
        } else if (done > 0) {
            candidate_t c = younger[i];
            rejected++; /* the older ones waited for more than this frame: false starts */
            deliver(&c, handler);
            return true;
        }
    }
    return false;
}

static void open_candidate(void) {
    candidate_t *c = &oldest;
    if (any_open) {
        if (n_younger == YOUNGER) { /* a flood of sync pairs: the oldest is the least likely */
            rejected++;
            promote();
        }
        c = &younger[n_younger++];
    }
    any_open = 1;
    c->header = 0;
    c->crc = 0xFFFF;
}

void frame_feed(uint8_t byte, frame_handler_t handler) {
    if (any_open) {
        history[head++ & (HISTORY - 1)] = byte; /* only a frame's bytes are ever read back */
        int8_t done = advance(&oldest, byte);
        if (done > 0) {
            candidate_t c = oldest;
            deliver(&c, handler);
            return;
        }
        if (n_younger && feed_younger(byte, handler)) return;
        if (done < 0) { /* the next candidate, advanced just now, takes its place */
            rejected++;
            promote();
        }
    }
    if (previous == 0xA5 && byte == 0x5A) open_candidate();
    previous = byte;
}

uint32_t frame_rejected(void) { return rejected; }
bool frame_between(void) { return !any_open; }
void frame_passed_over(void) { previous = 0; }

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
