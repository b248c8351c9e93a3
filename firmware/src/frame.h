/* Frames of docs/protocol.md: CRC-16/CCITT-FALSE, the host-frame parser, frame encoding. */
#ifndef TENTACLE_FRAME_H
#define TENTACLE_FRAME_H

#include <stdbool.h>
#include <stdint.h>

#define FRAME_OVERHEAD 8
#define FRAME_MAX_PAYLOAD 255

uint16_t frame_crc(const uint8_t *p, uint16_t n);

/* Called by frame_feed for each CRC-valid host frame. */
typedef void (*frame_handler_t)(uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len);

/* Feed one received byte; complete valid frames go to the handler. */
void frame_feed(uint8_t byte, frame_handler_t handler);
uint32_t frame_rejected(void); /* host frames that failed their CRC */

/* Write header and CRC around a payload already at out + 6; returns the frame's size. */
uint16_t frame_encode(uint8_t *out, uint8_t type, uint16_t seq, uint8_t len);

#endif
