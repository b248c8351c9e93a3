/* The hardware abstraction: everything board-specific sits behind these calls.
 *
 * A port to another board (ATmega2560, a 32-bit part) is one new hal_<board>.c that
 * implements them; main.c and frame.c do not change (docs/firmware.md, "Another board").
 * Units: microseconds on the device clock, ADC counts of HAL_ADC_BITS, servo angle in
 * 1/16 of a servo count (4096 counts per turn, 0 at neutral).
 */
#ifndef TENTACLE_HAL_H
#define TENTACLE_HAL_H

#include <stdbool.h>
#include <stdint.h>

#ifdef TENTACLE_ROBOT
#define HAL_ADC_CHANNELS 5 /* the tank's four, 4: the robot's position sensor (A4) */
#else
#define HAL_ADC_CHANNELS 4 /* 0: servo potentiometer, 1..3: pressure sensors p1..p3 */
#endif

/* One tick of the sampling clock: its time and the channels converted at it. */
typedef struct {
    uint32_t t_us;                   /* scheduled instant on the device clock */
    uint16_t adc[HAL_ADC_CHANNELS];  /* raw counts */
} hal_sample_t;

void hal_init(void);
uint32_t hal_micros(void);          /* the device clock, wraps at 2^32 us */

/* Sampling clock: restart at rate_hz; samples are then queued for hal_sample_get. */
void hal_sampling_start(uint16_t rate_hz);
bool hal_sample_get(hal_sample_t *out);   /* oldest queued sample, if any */
uint32_t hal_next_sample_us(void);        /* the instant of the next tick not yet taken */
uint16_t hal_samples_lost(void);          /* queue overflows since boot (main loop too slow) */

/* Servo: goal angle in 1/16 servo counts from neutral; takes effect at the next frame. */
void hal_servo_set(int32_t angle_q4);

/* Serial link (a ring buffer each way, sent and received on interrupts). */
#define HAL_UART_TX_RING 512U                  /* bytes: hal_uart_room() is at most one less */
uint16_t hal_uart_room(void);              /* free bytes in the transmit ring */
void hal_uart_write(const uint8_t *p, uint16_t n);  /* caller checked hal_uart_room */
int16_t hal_uart_read(void);               /* next received byte, or -1 */
uint8_t hal_uart_pending(void);            /* received bytes not yet read */
uint8_t hal_uart_peek(uint8_t i);          /* the i-th of them (i < hal_uart_pending()) */
void hal_uart_skip(uint8_t n);             /* drop n of them (n <= hal_uart_pending()) */

/* Load cell amplifier (HX711): true and the 24-bit reading when a conversion was ready. */
bool hal_load_poll(int32_t *counts);

/* Protocol v2's pins: the camera sync output (an LED) and the emergency-stop input. */
void hal_sync_set(bool lit);
bool hal_estop_asserted(void);             /* the input pulled low (its switch closed) */

void hal_idle(void);                       /* sleep until the next interrupt */
void hal_kick_watchdog(void);

#endif
