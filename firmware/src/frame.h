/* Frames of docs/protocol.md: CRC-16/CCITT-FALSE, the host-frame parser, frame encoding. */
#ifndef TENTACLE_FRAME_H
#define TENTACLE_FRAME_H

#include <stdbool.h>
#include <stdint.h>

#define FRAME_OVERHEAD 8
#define FRAME_MAX_PAYLOAD 255
/* Payload bytes the parser keeps: the longest command's (START_WAVE, 20) with room to spare.
 * A longer frame is still read to its end and CRC-checked, and handed on without its
 * payload, so that it can be refused (NAK BAD_LENGTH) rather than go unanswered. */
#define FRAME_MAX_KEPT 32

uint16_t frame_crc(const uint8_t *p, uint16_t n);

/* Called by frame_feed for each CRC-valid host frame; `payload` holds the payload only when
 * len <= FRAME_MAX_KEPT. */
typedef void (*frame_handler_t)(uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len);

/* Feed one received byte; complete valid frames go to the handler. The work per byte is
 * bounded (a few CRC steps), whatever the bytes. */
void frame_feed(uint8_t byte, frame_handler_t handler);
uint32_t frame_rejected(void); /* host frames that failed their CRC */

/* Between frames (none half-read): the caller may pass over whole frames unread, and then
 * tells the parser so (a sync pair cannot span them). */
bool frame_between(void);
void frame_passed_over(void);

/* Write header and CRC around a payload already at out + 6; returns the frame's size. */
uint16_t frame_encode(uint8_t *out, uint8_t type, uint16_t seq, uint8_t len);

#endif
