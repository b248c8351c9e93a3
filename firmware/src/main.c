/* The rig's firmware: docs/protocol.md version 2 on the HAL (hal.h).
 *
 * Interrupts do the timing (the sampling clock, the ADC chain, the servo pulses, the
 * serial rings); this main loop does the rest, one sample or one received byte at a
 * time: the state machine, the commands, the wave from a fixed-point phase accumulator,
 * the DATA frames and the watchdog. Nothing here blocks for longer than a frame.
 */
#include <avr/pgmspace.h>
#include <math.h>
#include <string.h>

#include "config.h"
#include "frame.h"
#include "hal.h"
#include "wave.h"

enum { IDENTIFY = 0x01, TARE, SET_RATE, START_WAVE, STOP, PARK, STATUS, HEARTBEAT };
enum { ACK = 0x80, NAK, DATA, WAVE_DONE, ERROR };
enum { PARKED = 0, IDLE, TARING, WAVE, FAULT };
enum { UNKNOWN_COMMAND = 1, BAD_LENGTH, BAD_ARGUMENT, BUSY, NOT_RUNNING,
       E_WATCHDOG = 16, SERVO_FAULT, SENSOR_FAULT, OVERRUN, INTERNAL = 21, E_ESTOP, E_STALL };
enum { COMPLETED = 0, STOPPED, PARKED_END, WATCHDOG_END, FAULT_END, ESTOP_END, STALL_END };
enum { FLAG_SYNC = 0x01, FLAG_ESTOP = 0x02 }; /* DATA flags */

#define COUNTS_CENTER 2048
#define Q4_PER_RAD 10430.378350470453f /* 4096 * 16 / (2 pi) */
#define MAX_EXCURSION_RAD 1.5707964f    /* the device's own end stops: 90 degrees */
#define MAX_FREQUENCY_HZ 20.0f

static uint8_t state = PARKED, last_error;
static uint16_t dev_seq, rate_hz = BOOT_RATE_HZ;
static uint32_t frames_sent, last_host_us;
static uint8_t host_heard; /* a valid frame came in this pass: the watchdog is fed after it */
static int32_t servo_q4;     /* the servo's goal, 1/16 counts from neutral */
static int32_t load_counts;  /* the HX711's latest reading, held between conversions */
static uint8_t overrun_pending;
static uint8_t estop_on; /* the e-stop input as last read (once per sample) */

/* The longest frame the device sends: IDENTIFY's ACK (head, fixed fields, the id). */
#define OUT_MAX (FRAME_OVERHEAD + 3 + 15 + sizeof FIRMWARE_ID - 1 + 2)
/* A command runs when at most two DATA frames wait in the transmit ring: its reply then
 * always fits with what the next samples add (DATA, WAVE_DONE, an ERROR), so neither the
 * reply nor the sample stream waits for the other, and the interrupts sending a reply
 * never take so much of the CPU that received bytes pile up behind them. */
#define DATA_LEN 23
#define DATA_FRAME (FRAME_OVERHEAD + DATA_LEN)
#define TAIL_ROOM (FRAME_OVERHEAD + 13 + FRAME_OVERHEAD + 2 + 64) /* WAVE_DONE, an ERROR */
#define COMMAND_ROOM (HAL_UART_TX_RING - 1 - 2 * DATA_FRAME)
_Static_assert(COMMAND_ROOM >= OUT_MAX + DATA_FRAME + TAIL_ROOM, "transmit ring too small");
/* Received bytes parsed per pass of the main loop: the samples wait for no more than these. */
#define RX_BYTES_PER_PASS 16
/* More received bytes than this waiting (half the receive ring, 1.3 ms at 1 Mbaud: no host
 * that waits for its replies gets this far ahead): the host sends faster than the device
 * can answer (a reply costs it four times a command's bytes) or even parse (a byte costs
 * about as much as its 10 us). A command completed then is not executed, and whole frames
 * waiting are passed over by their length byte, unchecked; both are counted as unanswered
 * (docs/protocol.md, "Flow"). */
#define RX_BACKLOG_MAX 128

/* The reply to the last command executed, re-sent for a retry (same type and seq). */
static uint8_t last_type = 0xFF, reply_pending;
static uint16_t last_seq;
static uint8_t reply[OUT_MAX];
static uint8_t reply_len;

static uint8_t out[OUT_MAX]; /* frame under construction */

/* A command whose reply does not fit the transmit ring yet waits here (one deep); one that
 * arrives meanwhile is not executed, gets no reply and is counted (the host retries it). */
static struct {
    uint8_t full, type, len;
    uint16_t seq;
    uint8_t payload[FRAME_MAX_KEPT];
} held;
static uint32_t unanswered;

static struct {
    uint32_t tag, n, k, t0, phase, inc;
    int32_t amp_q4, off_q4;
    uint16_t stall_n;               /* samples in a row with the servo far from its goal */
    uint16_t sync_every, sync_left; /* the sync output: lit when sync_left is 0 */
    wave_shape_t shape;
#ifdef TENTACLE_ROBOT
    int32_t pos0; /* the position sensor at sample 0, in 1/1024 of POSITION_FULL_SCALE_MM */
#endif
} wave;

static struct {
    uint16_t cmd_seq, left, total;
    int64_t load_sum;
    uint32_t p_sum[3];
} tare;

/* ---- output -------------------------------------------------------------------------- */

/* Never waits: a command runs only with COMMAND_ROOM free and DATA keeps TAIL_ROOM free, so
 * a frame that finds no room is a bug; it is lost and reported as an overrun. */
static void put(const uint8_t *p, uint16_t n) {
    if (hal_uart_room() >= n) hal_uart_write(p, n);
    else overrun_pending = 1;
}

static uint16_t emit(uint8_t type, uint8_t len) {
    uint16_t n = frame_encode(out, type, dev_seq++, len);
    frames_sent++;
    put(out, n);
    return n;
}

/* Keep the reply for a retry, if it answers the last command received. */
static void store_reply(uint8_t cmd_type, uint16_t cmd_seq, uint16_t n) {
    if (cmd_type != last_type || cmd_seq != last_seq) return;
    if (n <= sizeof reply) {
        memcpy(reply, out, n);
        reply_len = (uint8_t)n;
    } else {
        reply_len = 0;
    }
    reply_pending = 0;
}

/* ACK and NAK payloads start with the command's type and seq. */
static uint8_t *ack_head(uint8_t cmd_type, uint16_t cmd_seq) {
    out[6] = cmd_type;
    out[7] = (uint8_t)cmd_seq;
    out[8] = (uint8_t)(cmd_seq >> 8);
    return out + 9;
}

static void ack(uint8_t cmd_type, uint16_t cmd_seq, const void *data, uint8_t len) {
    memcpy(ack_head(cmd_type, cmd_seq), data, len);
    store_reply(cmd_type, cmd_seq, emit(ACK, 3 + len));
}

/* Texts live in flash (PSTR): SRAM is for buffers. */
static void nak_P(uint8_t cmd_type, uint16_t cmd_seq, uint8_t code, PGM_P text) {
    uint8_t *p = ack_head(cmd_type, cmd_seq);
    uint8_t n = (uint8_t)strlen_P(text);
    p[0] = code;
    p[1] = n;
    memcpy_P(p + 2, text, n);
    store_reply(cmd_type, cmd_seq, emit(NAK, 5 + n));
}

static void error_P(uint8_t code, PGM_P text) {
    uint8_t n = (uint8_t)strlen_P(text);
    last_error = code;
    out[6] = code;
    out[7] = n;
    memcpy_P(out + 8, text, n);
    emit(ERROR, 2 + n);
}

static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put_u32(uint8_t *p, uint32_t v) { memcpy(p, &v, 4); } /* AVR is little-endian */

/* ---- state changes ---------------------------------------------------------------------- */

static void end_wave(uint8_t reason, uint32_t t_end) {
    uint8_t *p = out + 6;
    hal_sync_set(0);
    put_u32(p, wave.tag);
    put_u32(p + 4, wave.k);
    put_u32(p + 8, t_end);
    p[12] = reason;
    emit(WAVE_DONE, 13);
    state = IDLE;
}

static void park(void) {
    if (state == WAVE) end_wave(PARKED_END, hal_micros());
    servo_q4 = 0;
    hal_servo_set(0);
    state = estop_on ? FAULT : PARKED; /* parked, but held in FAULT while the e-stop is */
}

static uint16_t counts_of(int32_t q4) { return (uint16_t)(COUNTS_CENTER + ((q4 + 8) >> 4)); }

/* The measured angle from the servo's potentiometer, or MEAS_NOT_AVAILABLE. */
static uint16_t measured_counts(uint16_t pot) {
    if (pot < POT_VALID_MIN || pot > POT_VALID_MAX) return MEAS_NOT_AVAILABLE;
    /* 2048 counts per 180 degrees; a fixed-point scale, not a division, per sample */
    const int32_t scale = (2048L * 65536L + (POT_COUNTS_PLUS90 - POT_COUNTS_MINUS90) / 2) /
                          (POT_COUNTS_PLUS90 - POT_COUNTS_MINUS90);
    int32_t c = ((int32_t)(pot - POT_COUNTS_MINUS90) * scale + 32768) >> 16; /* from -90 */
    return (uint16_t)(COUNTS_CENTER - 1024 + c);
}

/* ---- the wave ------------------------------------------------------------------------------ */

#ifdef TENTACLE_ROBOT
/* DATA position: the body's distance from where it was at the wave's sample 0, in 0.1 mm
 * (docs/protocol.md), from the draw-wire sensor on A4: POSITION_FULL_SCALE_MM per 1024
 * counts, rounded to the nearest 0.1 mm (a 2 m sensor: 19.53 counts of 0.1 mm per count). */
static int32_t position_of(const hal_sample_t *s) {
    int32_t raw = (int32_t)s->adc[4] * (POSITION_FULL_SCALE_MM * 10L);
    if (wave.k == 0) wave.pos0 = raw;
    return (raw - wave.pos0 + 512) >> 10;
}
#else
static int32_t position_of(const hal_sample_t *s) {
    (void)s;
    return POSITION_NOT_AVAILABLE;
}
#endif

/* The wave ends early (the e-stop, a stall): WAVE_DONE, the servo parked, the ERROR. */
static void cut_wave(uint8_t reason, uint32_t t_end, uint8_t code, PGM_P text) {
    end_wave(reason, t_end);
    park();
    error_P(code, text);
}

static void wave_sample(const hal_sample_t *s) {
    if ((int32_t)(s->t_us - wave.t0) < 0) return; /* converted before the wave began */
    /* |A| <= 90 deg = 2^14 in 1/16 counts and |unit| <= 2^14: the product fits 32 bits */
    int32_t q4 = wave.off_q4 + ((wave.amp_q4 * wave_unit_q14(&wave.shape, wave.phase) + 8192) >> 14);
    uint16_t cmd = counts_of(q4);
    uint16_t meas = measured_counts(s->adc[0]);
    uint8_t lit = wave.sync_every && wave.sync_left == 0;
    if (wave.sync_every) wave.sync_left = lit ? wave.sync_every - 1 : wave.sync_left - 1;
    hal_sync_set(lit);
    if (!estop_on) {
        servo_q4 = q4;
        hal_servo_set(q4);
    }
    uint8_t *p = out + 6;
    put_u32(p, s->t_us);
    put_u16(p + 4, cmd);
    put_u16(p + 6, meas);
    put_u16(p + 8, s->adc[1]);
    put_u16(p + 10, s->adc[2]);
    put_u16(p + 12, s->adc[3]);
    put_u32(p + 14, (uint32_t)load_counts);
    p[18] = (lit ? FLAG_SYNC : 0) | (estop_on ? FLAG_ESTOP : 0);
    put_u32(p + 19, (uint32_t)position_of(s));
    uint16_t n = frame_encode(out, DATA, dev_seq++, DATA_LEN);
    frames_sent++;
    if (hal_uart_room() >= n + TAIL_ROOM) {
        hal_uart_write(out, n);
    } else {
        overrun_pending = 1; /* the frame is lost; its seq is spent, so the host sees the gap */
    }
    wave.k++;
    wave.phase += wave.inc;
    if (estop_on) return cut_wave(ESTOP_END, s->t_us, E_ESTOP, PSTR("emergency stop: servo parked"));
    int16_t err = (int16_t)(meas - cmd);
    if (meas != MEAS_NOT_AVAILABLE && (err > STALL_COUNTS || err < -STALL_COUNTS)) {
        if (++wave.stall_n >= (uint32_t)STALL_MS * rate_hz / 1000)
            return cut_wave(STALL_END, s->t_us, E_STALL, PSTR("servo stalled: parked"));
    } else {
        wave.stall_n = 0;
    }
    if (wave.k >= wave.n) {
        end_wave(COMPLETED, s->t_us);
        servo_q4 = wave.off_q4; /* the wave's end: its offset */
        hal_servo_set(servo_q4);
    }
}

static float get_f32(const uint8_t *p) { float f; memcpy(&f, p, 4); return f; }
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t get_u32(const uint8_t *p) { uint32_t v; memcpy(&v, p, 4); return v; }

static void start_wave(uint16_t seq, const uint8_t *pl) {
    float f = get_f32(pl), a = get_f32(pl + 4), off = get_f32(pl + 8);
    uint16_t warmup = get_u16(pl + 12), measured = get_u16(pl + 14);
    float rise = get_f32(pl + 21);
    if (!isfinite(f) || !isfinite(a) || !isfinite(off) || !isfinite(rise))
        return nak_P(START_WAVE, seq, BAD_ARGUMENT, PSTR("non-finite wave parameter"));
    if (!(f > 0 && f <= MAX_FREQUENCY_HZ) || a < 0)
        return nak_P(START_WAVE, seq, BAD_ARGUMENT, PSTR("frequency or amplitude out of range"));
    if (fabsf(off) + a > MAX_EXCURSION_RAD)
        return nak_P(START_WAVE, seq, BAD_ARGUMENT, PSTR("excursion beyond the end stops"));
    if (measured < 1) return nak_P(START_WAVE, seq, BAD_ARGUMENT, PSTR("measured_cycles must be >= 1"));
    if (pl[20] >= SHAPE_COUNT) return nak_P(START_WAVE, seq, BAD_ARGUMENT, PSTR("unknown wave shape"));
    if (!(rise > 0 && rise < 1) || !wave_shape_init(&wave.shape, pl[20], rise))
        return nak_P(START_WAVE, seq, BAD_ARGUMENT, PSTR("rise fraction not in (0, 1)"));
    float n = roundf(((float)warmup + (float)measured) / f * (float)rate_hz);
    if (!(n < 4.0e9f)) return nak_P(START_WAVE, seq, BAD_ARGUMENT, PSTR("wave too long"));
    wave.tag = get_u32(pl + 16);
    wave.n = (uint32_t)n;
    wave.k = 0;
    wave.phase = 0;
    wave.inc = (uint32_t)lroundf(f / (float)rate_hz * 4294967296.0f);
    wave.amp_q4 = lroundf(a * Q4_PER_RAD);
    wave.off_q4 = lroundf(off * Q4_PER_RAD);
    wave.stall_n = 0;
    wave.sync_every = get_u16(pl + 25);
    wave.sync_left = 0;
    /* Sample 0 is the next sampling tick: later than anything already converted. */
    uint32_t t0 = hal_next_sample_us();
    wave.t0 = t0;
    state = WAVE;
    uint8_t data[8];
    put_u32(data, t0);
    put_u32(data + 4, wave.n);
    ack(START_WAVE, seq, data, 8);
    if (wave.n == 0) end_wave(COMPLETED, t0);
}

/* ---- tare: averaged over the next samples at rest; answered when done ----------------- */

static void tare_sample(const hal_sample_t *s) {
    tare.load_sum += load_counts;
    for (uint8_t i = 0; i < 3; i++) tare.p_sum[i] += s->adc[1 + i];
    if (--tare.left) return;
    float means[4];
    means[0] = (float)tare.load_sum / tare.total;
    for (uint8_t i = 0; i < 3; i++) means[1 + i] = (float)tare.p_sum[i] / tare.total;
    state = servo_q4 == 0 ? PARKED : IDLE;
    ack(TARE, tare.cmd_seq, means, 16);
}

static void start_tare(uint16_t seq, const uint8_t *pl) {
    uint16_t samples = get_u16(pl + 4);
    if (samples < 1) return nak_P(TARE, seq, BAD_ARGUMENT, PSTR("tare needs at least one sample"));
    memset(&tare, 0, sizeof tare);
    tare.cmd_seq = seq;
    tare.left = tare.total = samples;
    state = TARING;
    reply_pending = 1; /* a retry meanwhile waits for this reply */
}

/* ---- commands --------------------------------------------------------------------------- */

static const uint8_t payload_size[9] = {0xFF, 0, 6, 2, 27, 0, 0, 0, 0};

static void status_block(uint8_t *p) {
    p[0] = state;
    p[1] = last_error;
    put_u32(p + 2, hal_micros());
    put_u16(p + 6, counts_of(servo_q4));
    put_u32(p + 8, frames_sent + 1); /* counting the reply that carries it */
    put_u32(p + 12, frame_rejected() + unanswered);
    put_u16(p + 16, rate_hz);
    put_u16(p + 18, (uint16_t)(WATCHDOG_US / 1000));
}

static void identify(uint16_t seq) {
    static const char names[] PROGMEM = "\x02p1\x02p2\x02p3";
    static const char id[] PROGMEM = FIRMWARE_ID;
    uint8_t *p = ack_head(IDENTIFY, seq);
    uint8_t n = (uint8_t)strlen_P(id);
    p[0] = PROTOCOL_VERSION;
    p[1] = ADC_BITS;
    put_u16(p + 2, MAX_RATE_HZ);
    p[4] = 3;
    memcpy_P(p + 5, names, 9);
    p[14] = n;
    memcpy_P(p + 15, id, n);
    p[15 + n] = CAPABILITIES;
    p[16 + n] = SERVOS;
    store_reply(IDENTIFY, seq, emit(ACK, 3 + 15 + n + 2));
}

static void execute(uint8_t type, uint16_t seq, const uint8_t *pl, uint8_t len) {
    if (type < IDENTIFY || type > HEARTBEAT)
        return nak_P(type, seq, UNKNOWN_COMMAND, PSTR("unknown command type"));
    if (len != payload_size[type]) return nak_P(type, seq, BAD_LENGTH, PSTR("payload size wrong"));
    uint8_t busy = state == WAVE || state == TARING;
    if (state == FAULT && (type == TARE || type == SET_RATE || type == START_WAVE))
        return nak_P(type, seq, E_ESTOP, PSTR("emergency stop asserted: release it first"));
    uint8_t block[20];
    switch (type) {
    case IDENTIFY: identify(seq); break;
    case STATUS:
    case HEARTBEAT: status_block(block); ack(type, seq, block, 20); break;
    case SET_RATE: {
        uint16_t r = get_u16(pl);
        if (busy) return nak_P(type, seq, BUSY, PSTR("cannot change the rate during a wave"));
        if (r < 1 || r > MAX_RATE_HZ) return nak_P(type, seq, BAD_ARGUMENT, PSTR("rate not in 1..max_rate_hz"));
        rate_hz = r;
        hal_sampling_start(r);
        ack(type, seq, 0, 0);
        break;
    }
    case TARE:
        if (busy) return nak_P(type, seq, BUSY, PSTR("cannot tare during a wave"));
        start_tare(seq, pl);
        break;
    case START_WAVE:
        if (busy) return nak_P(type, seq, BUSY, PSTR("a wave is already playing"));
        start_wave(seq, pl);
        break;
    case STOP:
        if (state == WAVE) end_wave(STOPPED, hal_micros());
        ack(type, seq, 0, 0);
        break;
    case PARK:
        if (state == TARING) nak_P(TARE, tare.cmd_seq, INTERNAL, PSTR("tare cut short by PARK"));
        park();
        ack(type, seq, 0, 0);
        break;
    }
}

static void dispatch(uint8_t type, uint16_t seq, const uint8_t *pl, uint8_t len) {
    if (type == last_type && seq == last_seq) { /* a retry: the reply was lost */
        if (!reply_pending && reply_len) put(reply, reply_len);
        return;
    }
    last_type = type;
    last_seq = seq;
    reply_len = 0;
    reply_pending = 0;
    execute(type, seq, pl, len);
}

static void on_frame(uint8_t type, uint16_t seq, const uint8_t *pl, uint8_t len) {
    host_heard = 1; /* any valid frame feeds the watchdog (the clock is read once a pass) */
    if (held.full) {
        if (type != held.type || seq != held.seq) unanswered++; /* a retry of it: it will be */
        return;
    }
    if (hal_uart_pending() > RX_BACKLOG_MAX) {
        unanswered++;
        return;
    }
    if (hal_uart_room() >= COMMAND_ROOM) return dispatch(type, seq, pl, len);
    held.full = 1;
    held.type = type;
    held.seq = seq;
    held.len = len;
    if (len <= FRAME_MAX_KEPT) memcpy(held.payload, pl, len);
}

/* Behind the input: pass over the whole frames waiting, by their length, while the backlog
 * lasts; a frame not all received yet, or noise, is parsed as usual. */
static void shed_backlog(void) {
    while (frame_between() && hal_uart_pending() > RX_BACKLOG_MAX && hal_uart_peek(0) == 0xA5 &&
           hal_uart_peek(1) == 0x5A) {
        uint16_t n = FRAME_OVERHEAD + hal_uart_peek(2);
        if (hal_uart_pending() < n) return;
        hal_uart_skip((uint8_t)n);
        frame_passed_over();
        unanswered++;
    }
}

/* The held command, once its reply fits. */
static void dispatch_held(void) {
    if (!held.full || hal_uart_room() < COMMAND_ROOM) return;
    held.full = 0;
    dispatch(held.type, held.seq, held.payload, held.len);
}

/* ---- the loop ------------------------------------------------------------------------------ */

/* The e-stop input, read once a sample. Asserted outside a wave: parked, FAULT, reported
 * (a wave reports it itself, ending at this sample). Released: FAULT clears by itself. */
static void estop_input(void) {
    uint8_t on = hal_estop_asserted();
    if (on && !estop_on && state != WAVE) {
        estop_on = 1;
        if (state == TARING) nak_P(TARE, tare.cmd_seq, E_ESTOP, PSTR("tare cut short by the e-stop"));
        park();
        error_P(E_ESTOP, PSTR("emergency stop: servo parked"));
    } else if (!on && estop_on && state == FAULT) {
        state = PARKED;
    }
    estop_on = on;
}

int main(void) {
    hal_init();
    hal_servo_set(0);
    hal_sampling_start(rate_hz);
    last_host_us = hal_micros();
    for (;;) {
        /* Woken by every interrupt (a UART byte sent is one). A pass parses at most
         * RX_BYTES_PER_PASS bytes, then serves every sample waiting: under a flood at 2 kHz
         * that is up to 32 ms, an eighth of the chip watchdog's 250 ms (docs/firmware.md). */
        hal_kick_watchdog();
        dispatch_held();
        int16_t b;
        for (uint8_t i = 0; i < RX_BYTES_PER_PASS && (b = hal_uart_read()) >= 0; i++) {
            frame_feed((uint8_t)b, on_frame);
            shed_backlog();
        }
        if (host_heard) {
            host_heard = 0;
            last_host_us = hal_micros();
        }
        hal_sample_t s;
        while (hal_sample_get(&s)) { /* the samples first: the link's bytes can be shed */
            int32_t load;
            if (hal_load_poll(&load)) load_counts = load;
            estop_input();
            if (state == WAVE) wave_sample(&s);
            else if (state == TARING) tare_sample(&s);
            shed_backlog(); /* between two samples too: a flood must not fill the ring */
            if (overrun_pending && hal_uart_room() > 64) {
                overrun_pending = 0;
                error_P(OVERRUN, PSTR("transmit buffer full: samples lost"));
            }
            /* the watchdog, checked at every sample (a frame may postdate queued samples) */
            if (state == WAVE && (int32_t)(s.t_us - last_host_us) > (int32_t)WATCHDOG_US) {
                end_wave(WATCHDOG_END, hal_micros());
                error_P(E_WATCHDOG, PSTR("host silent: wave aborted, servo parked"));
                park();
            }
        }
        hal_idle();
    }
}
