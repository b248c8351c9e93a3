/* The wave's shapes in fixed point: no floating point and no division per sample.
 *
 * triangle: exact in the top 16 bits of the phase (as version 1 played it);
 * sine: a quarter-wave table of 257 Q14 entries (sine_table.h) interpolated linearly on the
 *       next 14 bits of the phase: at most 0.08 of an LSB of Q14 from sin() by the table,
 *       half an LSB by the rounding (docs/firmware.md, "Wave shapes");
 * asymmetric: two slopes, precomputed at START_WAVE (the only divisions), per sample one
 *       16 x 32-bit multiply.
 */
#include "wave.h"

#include <avr/pgmspace.h>

#include "sine_table.h"

uint8_t wave_shape_init(wave_shape_t *s, uint8_t shape, float rise_fraction) {
    s->shape = shape;
    s->rise16 = 32768;
    if (shape != SHAPE_ASYMMETRIC) return 1;
    float r = rise_fraction * 65536.0f + 0.5f;
    if (!(r >= 1.0f && r < 65536.0f)) return 0; /* outside what 1/65536 steps can hold */
    uint16_t rise = (uint16_t)r;
    s->rise16 = rise;
    /* rising: -1 .. +1 over rise16 phase steps: 32768 Q14 / rise16 per step, times 2^16 */
    s->up = (uint32_t)((2147483648UL + rise / 2) / rise);
    s->down = (uint32_t)((2147483648UL + (65536UL - rise) / 2) / (65536UL - rise));
    return 1;
}

/* tri(phase): 0 at 0, +1 at 1/4, 0 at 1/2, -1 at 3/4. */
static int16_t tri_q14(uint32_t phase) {
    uint16_t ph = (uint16_t)(phase >> 16);
    if (ph < 0x4000) return (int16_t)ph;
    if (ph < 0xC000) return (int16_t)(0x8000 - (int32_t)ph);
    return (int16_t)((int32_t)ph - 0x10000);
}

/* sin over a quarter, x in 0 .. 2^22 (a quarter cycle in 22 bits). */
static int16_t quarter_sine(uint32_t x) {
    uint16_t i = (uint16_t)(x >> 14);
    if (i >= 256) return 16384;
    int16_t a = (int16_t)pgm_read_word(&sine_q14[i]);
    int16_t b = (int16_t)pgm_read_word(&sine_q14[i + 1]);
    int32_t frac = (int32_t)(x & 0x3FFF);
    return (int16_t)(a + (((int32_t)(b - a) * frac + 8192) >> 14));
}

static int16_t sine_q14_of(uint32_t phase) {
    uint8_t quadrant = (uint8_t)(phase >> 30);
    uint32_t x = (phase >> 8) & 0x3FFFFF; /* 22 bits within the quadrant */
    if (quadrant & 1) x = 0x400000UL - x;  /* the falling quarters mirror the rising ones */
    int16_t v = quarter_sine(x);
    return quadrant & 2 ? (int16_t)-v : v;
}

static int16_t asym_q14(const wave_shape_t *s, uint32_t phase) {
    /* p = phase + r/2: 0 at the trough, the peak at r */
    uint16_t p = (uint16_t)((phase >> 16) + (s->rise16 >> 1));
    if (p < s->rise16) return (int16_t)(-16384 + (int32_t)(((uint32_t)p * s->up + 32768) >> 16));
    uint16_t q = (uint16_t)(p - s->rise16);
    return (int16_t)(16384 - (int32_t)(((uint32_t)q * s->down + 32768) >> 16));
}

int16_t wave_unit_q14(const wave_shape_t *s, uint32_t phase) {
    switch (s->shape) {
    case SHAPE_SINE: return sine_q14_of(phase);
    case SHAPE_ASYMMETRIC: return asym_q14(s, phase);
    default: return tri_q14(phase);
    }
}
