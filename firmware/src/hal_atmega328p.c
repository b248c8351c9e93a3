/* HAL for the ATmega328P at 16 MHz (Arduino Uno / Nano). Pins in docs/firmware.md:
 *   servo signal  D9  (PB1, OC1A)      servo wiper  A0 (ADC0)
 *   p1, p2, p3    A1, A2, A3 (ADC1..3) HX711 DOUT   D4 (PD4), HX711 PD_SCK D5 (PD5)
 *   serial        D0/D1 (USART0, through the board's USB bridge)
 *
 * Timer1 runs free at 2 MHz (prescaler 8) and is the only clock: its overflow count and
 * counter make the microsecond clock, compare unit A makes the servo pulses in hardware
 * (set/clear OC1A on match, so their edges do not jitter), compare unit B is the
 * sampling clock (software-scheduled, so every rate 1..MAX_RATE_HZ is exact on average).
 * Each sampling tick starts the ADC on channel 0; the ADC interrupt walks channels 1..3
 * and queues the sample for the main loop.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <util/atomic.h>
#include <util/delay.h>

#include <string.h>

#include "config.h"
#include "hal.h"

#define TICKS_PER_S 2000000UL
#define US_TO_TICKS(us) ((uint16_t)((us) * 2U))
#define ADMUX_BASE (_BV(REFS0)) /* AVcc reference, right-adjusted */
#define HX_DOUT PD4
#define HX_SCK PD5

/* ---- serial: one ring each way ------------------------------------------------------ */
#define TX_SIZE HAL_UART_TX_RING /* powers of two: the index wraps with a mask */
#define RX_SIZE 256U /* 2.5 ms at 1 Mbaud: the longest pass of the main loop under a flood */
static uint8_t tx_buf[TX_SIZE];
static volatile uint16_t tx_head, tx_tail;
static uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;

ISR(USART_UDRE_vect) {
    uint16_t t = tx_tail;
    if (t == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[t];
    tx_tail = (t + 1) & (TX_SIZE - 1);
}

ISR(USART_RX_vect) {
    uint8_t b = UDR0;
    uint8_t h = rx_head, next = (uint8_t)((h + 1) & (RX_SIZE - 1));
    if (next != rx_tail) { /* a full ring drops the byte: the host's CRC and retry see to it */
        rx_buf[h] = b;
        rx_head = next;
    }
}

uint16_t hal_uart_room(void) {
    uint16_t h, t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { h = tx_head; t = tx_tail; }
    return (uint16_t)((t - h - 1) & (TX_SIZE - 1));
}

void hal_uart_write(const uint8_t *p, uint16_t n) {
    uint16_t h = tx_head;
    uint16_t first = TX_SIZE - h < n ? TX_SIZE - h : n; /* up to the ring's end, then the rest */
    memcpy(tx_buf + h, p, first);
    memcpy(tx_buf, p + first, n - first);
    h = (h + n) & (TX_SIZE - 1);
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { tx_head = h; }
    UCSR0B |= _BV(UDRIE0);
}

int16_t hal_uart_read(void) {
    uint8_t t = rx_tail;
    if (t == rx_head) return -1;
    uint8_t b = rx_buf[t];
    rx_tail = (uint8_t)((t + 1) & (RX_SIZE - 1));
    return b;
}

uint8_t hal_uart_pending(void) { return (uint8_t)((rx_head - rx_tail) & (RX_SIZE - 1)); }
uint8_t hal_uart_peek(uint8_t i) { return rx_buf[(uint8_t)(rx_tail + i) & (RX_SIZE - 1)]; }
void hal_uart_skip(uint8_t n) { rx_tail = (uint8_t)((rx_tail + n) & (RX_SIZE - 1)); }

/* ---- the clock ------------------------------------------------------------------------ */
static volatile uint32_t ovf_count; /* Timer1 overflows: 32 768 us each */

ISR(TIMER1_OVF_vect) { ovf_count++; }

static uint32_t micros_locked(void) {
    uint32_t ovf = ovf_count;
    uint16_t t = TCNT1;
    if ((TIFR1 & _BV(TOV1)) && t < 0x8000) ovf++; /* overflowed, its interrupt not yet run */
    /* ovf * 32768 + t / 2 as (ovf * 65536 + t) / 2: byte moves, not a 15-step shift loop
     * (this runs for every host frame); bit 16 of ovf is the result's bit 31 */
    return ((((uint32_t)(uint16_t)ovf << 16) | t) >> 1) | ((ovf & 0x10000UL) << 15);
}

uint32_t hal_micros(void) {
    uint32_t us;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { us = micros_locked(); }
    return us;
}

/* ---- servo pulses on OC1A --------------------------------------------------------------- */
static volatile uint16_t pulse_next = US_TO_TICKS(SERVO_CENTER_US);
static uint16_t pulse_now = US_TO_TICKS(SERVO_CENTER_US);

/* The robot build's second and third servos: D10 (PB2) and D11 (PB3), raised and lowered
 * here, a few microseconds after OC1A's own edges (docs/firmware.md, "The robot build").
 * PORTB's bit 1 follows OC1A's level: the compare unit owns the pin (the bit does nothing
 * on the chip), but a simulator that drives the pin from PORTB on every write sees D9
 * unchanged. */
#ifdef TENTACLE_ROBOT
#define ROBOT_SERVO_PINS (_BV(PB2) | _BV(PB3))
#define ROBOT_SERVOS_UP() (PORTB |= ROBOT_SERVO_PINS | _BV(PB1))
#define ROBOT_SERVOS_DOWN() (PORTB &= (uint8_t)~(ROBOT_SERVO_PINS | _BV(PB1)))
/* An OC1A edge while another interrupt runs: D10 and D11 follow it there (the sampling
 * interrupt's wait, up to 16 us, would otherwise widen their pulse by as much); the compare
 * interrupt, when it runs, finds them already where they belong. */
#define ROBOT_SERVOS_FOLLOW()                                                    \
    do {                                                                         \
        if (TIFR1 & _BV(OCF1A)) {                                                \
            if (TCCR1A & _BV(COM1A0)) ROBOT_SERVOS_UP();                         \
            else ROBOT_SERVOS_DOWN();                                            \
        }                                                                        \
    } while (0)
#else
#define ROBOT_SERVO_PINS 0
#define ROBOT_SERVOS_UP()
#define ROBOT_SERVOS_DOWN()
#define ROBOT_SERVOS_FOLLOW()
#endif

ISR(TIMER1_COMPA_vect) {
    if (TCCR1A & _BV(COM1A0)) { /* the pin just went high: clear it after the pulse */
        ROBOT_SERVOS_UP();
        pulse_now = pulse_next;
        TCCR1A = _BV(COM1A1);
        OCR1A += pulse_now;
    } else { /* the pulse ended: set the pin at the next frame */
        ROBOT_SERVOS_DOWN();
        TCCR1A = _BV(COM1A1) | _BV(COM1A0);
        OCR1A += US_TO_TICKS(SERVO_FRAME_US) - pulse_now;
    }
}

void hal_servo_set(int32_t angle_q4) {
    /* 1/16 counts -> ticks: 1000 us (2000 ticks) per 1024 counts (90 degrees). */
    /* x * 2000 / 16384, rounded: a shift, not a 32-bit division (hundreds of cycles) */
    int32_t ticks = (int32_t)US_TO_TICKS(SERVO_CENTER_US) +
                    ((angle_q4 * (2L * SERVO_US_PER_90DEG) + 8192) >> 14);
    if (ticks < (int32_t)US_TO_TICKS(SERVO_MIN_US)) ticks = US_TO_TICKS(SERVO_MIN_US);
    if (ticks > (int32_t)US_TO_TICKS(SERVO_MAX_US)) ticks = US_TO_TICKS(SERVO_MAX_US);
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { pulse_next = (uint16_t)ticks; }
}

/* ---- sampling clock and ADC chain -------------------------------------------------------- */
#define SAMPLE_RING 8U
static hal_sample_t ring[SAMPLE_RING];
static volatile uint8_t ring_head, ring_tail;
static volatile uint16_t lost;
static hal_sample_t current;
static volatile uint8_t chan, adc_busy;
static uint32_t wait_ticks, period_ticks, next_us;
static uint16_t rem_ticks, acc, rate;
static uint8_t half_tick;

/* Compare B fires LEAD_TICKS before each sampling instant; the interrupt then waits for
 * the instant itself with interrupts still off and starts the conversion on it, so the
 * sampling instant does not move with the latency of whatever interrupt or sleep was in
 * progress (worst case 174 cycles, the ADC's own interrupt): only with the 8-cycle timer
 * tick and the polling loop. */
#define LEAD_TICKS 32 /* 16 us */

ISR(TIMER1_COMPB_vect) {
    if (wait_ticks == 0) { /* LEAD_TICKS before a sampling instant */
        uint16_t at = OCR1B + LEAD_TICKS;
        while ((int16_t)(TCNT1 - at) < 0) ROBOT_SERVOS_FOLLOW();
        if (adc_busy) {
            lost++; /* the last chain has not finished: this tick is skipped */
        } else {
            ADCSRA |= _BV(ADSC); /* sample-and-hold of channel 0 now */
            adc_busy = 1;
            chan = 0;
            current.t_us = next_us;
        }
        uint32_t p = period_ticks;
        if (rem_ticks) { /* rates that do not divide 2 MHz: exact on average */
            acc += rem_ticks;
            if (acc >= rate) {
                acc -= rate;
                p++;
            }
        }
        uint32_t twice = p + half_tick; /* microseconds advance by ticks / 2, carrying the half */
        next_us += twice >> 1;
        half_tick = (uint8_t)(twice & 1);
        wait_ticks = p;
    }
    uint16_t step = wait_ticks > 0xF000 ? 0xF000 : (uint16_t)wait_ticks;
    OCR1B += step;
    wait_ticks -= step;
}

ISR(ADC_vect) {
    current.adc[chan] = ADC;
    if (++chan < HAL_ADC_CHANNELS) {
        ADMUX = ADMUX_BASE | chan;
        ADCSRA |= _BV(ADSC);
        return;
    }
    ADMUX = ADMUX_BASE; /* channel 0, ready for the next tick */
    uint8_t h = ring_head, next = (uint8_t)((h + 1) & (SAMPLE_RING - 1));
    if (next == ring_tail) {
        lost++;
    } else {
        ring[h] = current;
        ring_head = next;
    }
    adc_busy = 0;
}

void hal_sampling_start(uint16_t rate_hz) {
    ATOMIC_BLOCK(ATOMIC_FORCEON) {
        rate = rate_hz;
        period_ticks = TICKS_PER_S / rate_hz;
        rem_ticks = (uint16_t)(TICKS_PER_S % rate_hz);
        acc = 0;
        half_tick = 0;
        uint16_t t = TCNT1;
        uint32_t ovf = ovf_count;
        if ((TIFR1 & _BV(TOV1)) && t < 0x8000) ovf++;
        uint16_t even = (uint16_t)(t & 1); /* start on an even tick: whole microseconds */
        OCR1B = (uint16_t)(t + even + 200 - LEAD_TICKS); /* the first sample 100 us from now */
        next_us = (ovf << 15) + (((uint32_t)t + even) >> 1) + 100;
        wait_ticks = 0;
        TIFR1 = _BV(OCF1B);
        ring_tail = ring_head;
    }
}

bool hal_sample_get(hal_sample_t *out) {
    uint8_t t = ring_tail;
    if (t == ring_head) return false;
    *out = ring[t];
    ring_tail = (uint8_t)((t + 1) & (SAMPLE_RING - 1));
    return true;
}

uint32_t hal_next_sample_us(void) {
    uint32_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = next_us; }
    return t;
}

uint16_t hal_samples_lost(void) {
    uint16_t n;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { n = lost; }
    return n;
}

/* ---- HX711, bit-banged --------------------------------------------------------------------- */
bool hal_load_poll(int32_t *counts) {
    if (PIND & _BV(HX_DOUT)) return false; /* DOUT high: no conversion ready */
    uint32_t v = 0;
    for (uint8_t i = 0; i < 25; i++) { /* 24 data bits, then one pulse: channel A, gain 128 */
        PORTD |= _BV(HX_SCK);
        _delay_us(1);
        if (i < 24) v = (v << 1) | ((PIND & _BV(HX_DOUT)) ? 1 : 0);
        PORTD &= (uint8_t)~_BV(HX_SCK);
        _delay_us(1);
    }
    if (v & 0x800000UL) v |= 0xFF000000UL; /* 24-bit two's complement to 32 */
    *counts = (int32_t)v;
    return true;
}

/* ---- power, watchdog, set-up ------------------------------------------------------------ */
void hal_idle(void) {
    cli();
    if (ring_tail == ring_head && rx_tail == rx_head) {
        sleep_enable();
        sei();
        sleep_cpu(); /* any interrupt wakes: a sample, a byte, the clock */
        sleep_disable();
    }
    sei();
}

void hal_kick_watchdog(void) { wdt_reset(); }

/* ---- protocol v2 pins: sync LED on D7 (PD7), e-stop switch on D2 (PD2, pull-up) -------- */
void hal_sync_set(bool lit) {
    if (lit) PORTD |= _BV(PD7);
    else PORTD &= (uint8_t)~_BV(PD7);
}

bool hal_estop_asserted(void) { return !(PIND & _BV(PD2)); }

void hal_init(void) {
    MCUSR = 0;
    wdt_disable();
    /* serial: 1 Mbaud, 8N1, double speed */
    UCSR0A = _BV(U2X0); /* before the divisor: a simulator derives the baud rate from both */
    UBRR0 = (uint16_t)(F_CPU / (8UL * BAUD) - 1);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
    /* HX711: SCK low (high for 60 us would power it down) */
    DDRD |= _BV(HX_SCK);
    PORTD &= (uint8_t)~_BV(HX_SCK);
    DDRD &= (uint8_t)~_BV(HX_DOUT);
    /* sync LED: an output, dark; e-stop: an input with its pull-up (open switch: high) */
    DDRD |= _BV(PD7);
    PORTD &= (uint8_t)~_BV(PD7);
    DDRD &= (uint8_t)~_BV(PD2);
    PORTD |= _BV(PD2);
    /* ADC: AVcc reference, 125 kHz (16 MHz / 128), interrupt per conversion */
    DIDR0 = (uint8_t)((1U << HAL_ADC_CHANNELS) - 1); /* the analogue inputs' digital buffers off */
    ADMUX = ADMUX_BASE;
    ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    /* Timer1: free-running at 2 MHz; servo edges on OC1A (D9) */
    DDRB |= _BV(PB1) | ROBOT_SERVO_PINS;
    TCCR1A = _BV(COM1A1) | _BV(COM1A0); /* the first match sets the pin: a frame starts */
    TCCR1B = _BV(CS11);
    OCR1A = TCNT1 + 1000;
    TIMSK1 = _BV(TOIE1) | _BV(OCIE1A) | _BV(OCIE1B);
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();
    wdt_enable(WDTO_250MS);
}
