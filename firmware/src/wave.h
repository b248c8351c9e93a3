/* The wave's shapes (docs/protocol.md, "The wave"): the unit wave in Q14 of a 32-bit phase.
 * Every shape is 0 at phase 0, rising, +1 (16384) at its peak. */
#ifndef TENTACLE_WAVE_H
#define TENTACLE_WAVE_H
#include <stdint.h>

enum { SHAPE_TRIANGLE = 0, SHAPE_SINE = 1, SHAPE_ASYMMETRIC = 2, SHAPE_COUNT };

typedef struct {
    uint8_t shape;
    uint16_t rise16;    /* asymmetric: the rising share of the period, in 1/65536 (1..65535) */
    uint32_t up, down;  /* asymmetric: Q14 per phase step of 2^-16 cycle, times 2^16 */
} wave_shape_t;

/* Set up ``s`` for a shape and rise fraction; 0 when the rise fraction is not usable. */
uint8_t wave_shape_init(wave_shape_t *s, uint8_t shape, float rise_fraction);
/* The unit wave at ``phase`` (2^32 per cycle), Q14: -16384 .. 16384. */
int16_t wave_unit_q14(const wave_shape_t *s, uint32_t phase);

#endif
