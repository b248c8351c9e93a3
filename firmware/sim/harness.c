/* Co-simulation harness: the unmodified firmware ELF on libsimavr, its UART on a pty.
 *
 * Built as a shared library (firmware/build/libtentacle-simavr.so) that the Python plant
 * process (drivers.sim.cosim) drives through ctypes, one millisecond of device time per
 * call: the plant sets the analogue inputs and the load, runs the device, reads the
 * servo pulse back and steps the twin. The harness itself does the parts' electrical side:
 *   - UART0 <-> a pseudo-terminal (the host opens its slave like any serial device);
 *     bytes are never dropped: when the host does not read, the device is not advanced;
 *   - servo: the width of each pulse on PB1 (D9), timed in cycles;
 *   - ADC: the plant's voltage of a channel is latched when its conversion starts;
 *   - HX711: conversions at 80 Hz (the mean of the load since the last one), shifted out
 *     on DOUT (PD4) on the rising edges of PD_SCK (PD5), as the datasheet's timing says;
 *   - measurements in cycles: each interrupt's duration, the sampling instants (the start
 *     of channel 0's conversion), the cycles the CPU slept;
 *   - protocol v2's pins: the e-stop switch on PD2 (D2; open, i.e. high, unless the plant
 *     closes it), the sync LED on PD7 (D7; its rising edges logged in cycles), and every
 *     servo pulse (its rising edge and width) logged for the shape measurement;
 *   - the robot build's other two servos on PB2 (D10) and PB3 (D11), timed and logged as
 *     D9's; its position sensor is ADC4 (A4), set like any analogue input.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_interrupts.h>
#include <sim_irq.h>

#define F_CPU 16000000UL
#define BUF 65536
#define TX_HIGH 16384     /* device bytes the host has not read: above this the device waits */
#define N_VECTORS 27
#define TRIGGER_LOG 8192  /* channel-0 conversion starts kept for the jitter measurement */

typedef struct {
    uint64_t cycles, slept_cycles, uart_out, uart_in;
    uint64_t isr_count[N_VECTORS], isr_cycles[N_VECTORS];
    uint32_t isr_max[N_VECTORS];
    uint32_t pulses, hx_conversions;
    uint32_t boots;          /* times the CPU started at the reset vector (power-on included) */
    uint32_t max_kick_gap;   /* most cycles between two watchdog resets (WDR), since boot */
} tsim_stats_t;

static avr_t *avr;
static char pty_name[128];
static int master_fd = -1, slave_fd = -1;
static uint8_t to_host[BUF];
static size_t to_host_len;
static uint8_t from_host[BUF];
static size_t from_host_len, from_host_pos;
static int uart_xon = 1;
static uint32_t analog_mv[8];
static tsim_stats_t stats;
static uint64_t isr_entry[N_VECTORS];
static uint64_t last_kick;
#define OPCODE_WDR 0x95A8
static uint64_t pulse_rise;
static double pulse_us;
static uint64_t triggers[TRIGGER_LOG];
static uint32_t trigger_count;
#define EDGE_LOG 8192
static uint64_t sync_rises[EDGE_LOG];
static uint32_t sync_count;
static uint64_t pulse_rises[EDGE_LOG];
static double pulse_widths[EDGE_LOG];
static uint32_t pulse_count;
static avr_irq_t *estop_pin;
void tsim_set_estop(int closed);
/* snooped traffic for the plant (which waves were played, and when) */
static uint8_t snoop[2][BUF];
static size_t snoop_len[2];
/* HX711 */
static int64_t load_sum;
static uint32_t load_n;
static int32_t load_last;
static uint32_t hx_shift;
static int hx_bit = -1; /* -1: no data ready; 0..24: bits clocked so far */
static int hx_pending;
static avr_irq_t *hx_dout;
static avr_irq_t *uart_in_irq;
static avr_irq_t *adc_in[8];
static avr_uart_t *uart0;

static void snoop_add(int dir, uint8_t b) {
    if (snoop_len[dir] < BUF) snoop[dir][snoop_len[dir]++] = b;
}

static void on_uart_out(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (to_host_len < BUF) to_host[to_host_len++] = (uint8_t)value;
    snoop_add(1, (uint8_t)value);
    stats.uart_out++;
}
static void on_xon(avr_irq_t *irq, uint32_t value, void *param) { (void)irq; (void)value; (void)param; uart_xon = 1; }
static void on_xoff(avr_irq_t *irq, uint32_t value, void *param) { (void)irq; (void)value; (void)param; uart_xon = 0; }

static void feed_uart(void) {
    while (uart_xon && from_host_pos < from_host_len) {
        uint8_t b = from_host[from_host_pos++];
        snoop_add(0, b);
        stats.uart_in++;
        avr_raise_irq(uart_in_irq, b);
    }
    if (from_host_pos == from_host_len) from_host_pos = from_host_len = 0;
}

static void on_servo_pin(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (value) {
        pulse_rise = avr->cycle;
    } else if (pulse_rise) {
        pulse_us = (double)(avr->cycle - pulse_rise) * 1e6 / F_CPU;
        stats.pulses++;
        pulse_rises[pulse_count % EDGE_LOG] = pulse_rise;
        pulse_widths[pulse_count % EDGE_LOG] = pulse_us;
        pulse_count++;
    }
}

/* The robot build's other two servos, D10 (PB2) and D11 (PB3): each pulse's rising edge
 * (cycles) and width (us), as D9's. */
#define EXTRA_SERVOS 2
static uint64_t extra_rise[EXTRA_SERVOS];
static double extra_us[EXTRA_SERVOS];
static uint64_t extra_rises[EXTRA_SERVOS][EDGE_LOG];
static double extra_widths[EXTRA_SERVOS][EDGE_LOG];
static uint32_t extra_count[EXTRA_SERVOS];

static void on_extra_servo_pin(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    unsigned i = (unsigned)(uintptr_t)param;
    if (value) {
        extra_rise[i] = avr->cycle;
    } else if (extra_rise[i]) {
        extra_us[i] = (double)(avr->cycle - extra_rise[i]) * 1e6 / F_CPU;
        extra_rises[i][extra_count[i] % EDGE_LOG] = extra_rise[i];
        extra_widths[i][extra_count[i] % EDGE_LOG] = extra_us[i];
        extra_count[i]++;
    }
}

static void on_sync_pin(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (value) sync_rises[sync_count++ % EDGE_LOG] = avr->cycle;
}

static void on_adc_trigger(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    union { avr_adc_mux_t mux; uint32_t v; } e = { .v = value };
    unsigned src = e.mux.src & 7;
    avr_raise_irq(adc_in[src], analog_mv[src]);
    if (src == 0) triggers[trigger_count++ % TRIGGER_LOG] = avr->cycle;
}

static void hx_convert(void) {
    if (hx_bit > 0) { hx_pending = 1; return; } /* mid-read: the new result waits */
    if (load_n) load_last = (int32_t)(load_sum / (int64_t)load_n);
    load_sum = 0;
    load_n = 0;
    hx_shift = (uint32_t)load_last & 0xFFFFFF;
    hx_bit = 0;
    stats.hx_conversions++;
    avr_raise_irq(hx_dout, 0); /* DOUT low: data ready */
}

static avr_cycle_count_t hx_timer(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a; (void)param;
    hx_convert();
    return when + F_CPU / 80; /* 80 samples/s */
}

static void on_hx_sck(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (!value || hx_bit < 0) return;
    if (hx_bit < 24) {
        avr_raise_irq(hx_dout, (hx_shift >> (23 - hx_bit)) & 1);
        hx_bit++;
    } else { /* the 25th pulse: channel A, gain 128 next; DOUT high until the next result */
        avr_raise_irq(hx_dout, 1);
        hx_bit = -1;
        if (hx_pending) { hx_pending = 0; hx_convert(); }
    }
}

static void on_vector(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    unsigned v = (unsigned)(uintptr_t)param;
    if (v >= N_VECTORS) return;
    if (value) {
        isr_entry[v] = avr->cycle;
    } else if (isr_entry[v]) {
        uint64_t d = avr->cycle - isr_entry[v];
        stats.isr_count[v]++;
        stats.isr_cycles[v] += d;
        if (d > stats.isr_max[v]) stats.isr_max[v] = (uint32_t)d;
        isr_entry[v] = 0;
    }
}

/* The core calls this when the CPU sleeps, with the cycles it skips (plus one): they are
 * the idle time. No real sleep here: the caller paces device time to the wall clock. */
static void on_sleep(avr_t *a, avr_cycle_count_t howlong) {
    (void)a;
    stats.slept_cycles += howlong + 1;
}

static int open_pty(void) {
    struct termios tio;
    if (openpty(&master_fd, &slave_fd, pty_name, NULL, NULL) < 0) return -1;
    cfmakeraw(&tio);
    tcgetattr(slave_fd, &tio);
    cfmakeraw(&tio);
    tcsetattr(slave_fd, TCSANOW, &tio);
    fcntl(master_fd, F_SETFL, fcntl(master_fd, F_GETFL) | O_NONBLOCK);
    return 0;
}

/* One simulated board per process: a second init starts afresh. */
static void reset_state(void) {
    memset(&stats, 0, sizeof stats);
    memset(isr_entry, 0, sizeof isr_entry);
    to_host_len = from_host_len = from_host_pos = 0;
    snoop_len[0] = snoop_len[1] = 0;
    trigger_count = 0;
    sync_count = 0;
    pulse_count = 0;
    pulse_rise = 0;
    pulse_us = 0;
    memset(extra_rise, 0, sizeof extra_rise);
    memset(extra_us, 0, sizeof extra_us);
    memset(extra_count, 0, sizeof extra_count);
    last_kick = 0;
    load_sum = 0;
    load_n = 0;
    load_last = 0;
    hx_bit = -1;
    hx_pending = 0;
    uart_xon = 1;
    uart0 = NULL;
    if (master_fd >= 0) close(master_fd);
    if (slave_fd >= 0) close(slave_fd);
    master_fd = slave_fd = -1;
}

int tsim_init(const char *elf_path) {
    elf_firmware_t fw;
    reset_state();
    memset(&fw, 0, sizeof fw);
    /* libsimavr prints while loading ("Loaded N .text"); stdout belongs to the caller's
     * protocol and stderr to its user: both are silenced meanwhile (failures return codes) */
    fflush(stdout);
    fflush(stderr);
    int saved_stdout = dup(1), saved_stderr = dup(2);
    int devnull = open("/dev/null", O_WRONLY);
    dup2(devnull, 1);
    dup2(devnull, 2);
    close(devnull);
    int rc = elf_read_firmware(elf_path, &fw);
    if (rc == 0) {
        avr = avr_make_mcu_by_name("atmega328p");
        if (avr) {
            avr_init(avr);
            avr->frequency = F_CPU;
            avr->vcc = avr->avcc = avr->aref = 5000;
            avr->sleep = on_sleep;
            avr->log = LOG_ERROR;
            avr_load_firmware(avr, &fw);
            avr->frequency = F_CPU;
        }
    }
    fflush(stdout);
    fflush(stderr);
    dup2(saved_stdout, 1);
    dup2(saved_stderr, 2);
    close(saved_stdout);
    close(saved_stderr);
    if (rc != 0) {
        fprintf(stderr, "harness: cannot read firmware %s\n", elf_path);
        return -1;
    }
    if (!avr) return -2;

    uart_in_irq = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_xoff, NULL);
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);

    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 1), on_servo_pin, NULL);
    for (uintptr_t i = 0; i < EXTRA_SERVOS; i++)
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 2 + i),
                                on_extra_servo_pin, (void *)i);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER), on_adc_trigger, NULL);
    hx_dout = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 4);
    avr_raise_irq(hx_dout, 1);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 5), on_hx_sck, NULL);
    avr_cycle_timer_register(avr, F_CPU / 80, hx_timer, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 7), on_sync_pin, NULL);
    estop_pin = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2);
    tsim_set_estop(0); /* the switch open: the pull-up holds D2 high */

    for (int i = 0; i < avr->interrupts.vector_count; i++) {
        avr_int_vector_t *vec = avr->interrupts.vector[i];
        if (vec && vec->vector < N_VECTORS)
            avr_irq_register_notify(vec->irq + AVR_INT_IRQ_RUNNING, on_vector, (void *)(uintptr_t)vec->vector);
    }
    for (int i = 0; i < 8; i++) {
        analog_mv[i] = 2500;
        adc_in[i] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + i);
    }
    return open_pty();
}

const char *tsim_pty(void) { return pty_name; }
void tsim_set_analog_mv(int ch, uint32_t mv) { if (ch >= 0 && ch < 8) analog_mv[ch] = mv; }
void tsim_add_load(int32_t counts) { load_sum += counts; load_n++; }
/* One call per tick: channels 0..3 in millivolts and the load cell's counts. */
void tsim_set_inputs(const uint32_t *mv, int32_t load) {
    for (int i = 0; i < 4; i++) analog_mv[i] = mv[i] > 5000 ? 5000 : mv[i];
    tsim_add_load(load);
}
double tsim_pulse_us(void) { return pulse_us; }
uint64_t tsim_cycles(void) { return avr->cycle; }
int tsim_state(void) { return avr->state; }
void tsim_stats(tsim_stats_t *out) { *out = stats; out->cycles = avr->cycle; }

/* Conversion starts of channel 0 (cycles), oldest first; returns how many were copied. */
uint32_t tsim_triggers(uint64_t *out, uint32_t max) {
    uint32_t n = trigger_count < TRIGGER_LOG ? trigger_count : TRIGGER_LOG;
    if (n > max) n = max;
    for (uint32_t i = 0; i < n; i++) out[i] = triggers[(trigger_count - n + i) % TRIGGER_LOG];
    return n;
}

/* The e-stop switch: 1 closed (D2 pulled to ground: asserted), 0 open. */
static int estop_closed;
void tsim_set_estop(int closed) {
    estop_closed = closed;
    /* the pin's level whatever the firmware writes to PORTD (simavr re-applies the pull-up
     * on every PORTD write unless the pin's external level is set) */
    avr_ioport_external_t ext = {.name = 'D', .mask = 1 << 2, .value = closed ? 0 : 1 << 2};
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('D'), &ext);
    avr_raise_irq(estop_pin, closed ? 0 : 1);
}

/* Rising edges of the sync LED (cycles), oldest first; returns how many were copied. */
uint32_t tsim_sync_rises(uint64_t *out, uint32_t max) {
    uint32_t n = sync_count < EDGE_LOG ? sync_count : EDGE_LOG;
    if (n > max) n = max;
    for (uint32_t i = 0; i < n; i++) out[i] = sync_rises[(sync_count - n + i) % EDGE_LOG];
    return n;
}

/* Servo pulses: rising edge (cycles) and width (us), oldest first; how many were copied. */
uint32_t tsim_pulses(uint64_t *rises, double *widths, uint32_t max) {
    uint32_t n = pulse_count < EDGE_LOG ? pulse_count : EDGE_LOG;
    if (n > max) n = max;
    for (uint32_t i = 0; i < n; i++) {
        uint32_t j = (pulse_count - n + i) % EDGE_LOG;
        rises[i] = pulse_rises[j];
        widths[i] = pulse_widths[j];
    }
    return n;
}

/* Servo `servo` (0: D9, 1: D10, 2: D11): the width of its last pulse (us, 0 before any). */
double tsim_servo_us(int servo) {
    if (servo == 0) return pulse_us;
    return servo > 0 && servo <= EXTRA_SERVOS ? extra_us[servo - 1] : 0.0;
}

/* Servo `servo`'s pulses (1: D10, 2: D11; 0: D9's, as tsim_pulses), oldest first. */
uint32_t tsim_servo_pulses(int servo, uint64_t *rises, double *widths, uint32_t max) {
    if (servo == 0) return tsim_pulses(rises, widths, max);
    if (servo < 0 || servo > EXTRA_SERVOS) return 0;
    unsigned s = (unsigned)servo - 1;
    uint32_t n = extra_count[s] < EDGE_LOG ? extra_count[s] : EDGE_LOG;
    if (n > max) n = max;
    for (uint32_t i = 0; i < n; i++) {
        uint32_t j = (extra_count[s] - n + i) % EDGE_LOG;
        rises[i] = extra_rises[s][j];
        widths[i] = extra_widths[s][j];
    }
    return n;
}

/* The bytes seen on the wire since the last call: dir 0 host->device, 1 device->host. */
size_t tsim_snoop(int dir, uint8_t *out, size_t max) {
    size_t n = snoop_len[dir] < max ? snoop_len[dir] : max;
    memcpy(out, snoop[dir], n);
    memmove(snoop[dir], snoop[dir] + n, snoop_len[dir] - n);
    snoop_len[dir] -= n;
    return n;
}

/* simavr 1.6 times every UART word as 11 bits (a parity bit always counted); 8N1 is 10.
 * Corrected once the firmware has set the rate, so the link carries what a real one does. */
static void uart_8n1(void) {
    if (!uart0) {
        for (avr_io_t *io = avr->io_port; io; io = io->next)
            if (io->kind && strcmp(io->kind, "uart") == 0 && ((avr_uart_t *)io)->name == '0')
                uart0 = (avr_uart_t *)io;
        if (!uart0) return;
    }
    if (uart0->cycles_per_byte && uart0->cycles_per_byte % 11 == 0)
        uart0->cycles_per_byte = uart0->cycles_per_byte / 11 * 10;
}

static void pty_io(void) {
    while (to_host_len) {
        ssize_t w = write(master_fd, to_host, to_host_len);
        if (w <= 0) break;
        memmove(to_host, to_host + w, to_host_len - (size_t)w);
        to_host_len -= (size_t)w;
    }
    if (from_host_len < BUF) {
        ssize_t r = read(master_fd, from_host + from_host_len, BUF - from_host_len);
        if (r > 0) from_host_len += (size_t)r;
    }
}

/* Before each instruction: a start at the reset vector is a boot (a watchdog reset is one),
 * and a WDR the main loop's kick, so the longest gap between kicks is the watchdog's margin. */
static void watch_cpu(void) {
    if (avr->pc == 0) { /* a reset ends a gap too: a watchdog reset is the longest */
        tsim_set_estop(estop_closed); /* a reset clears PIND: the switch is still there */
        uint64_t gap = avr->cycle - last_kick;
        if (stats.boots++ && gap > stats.max_kick_gap) stats.max_kick_gap = (uint32_t)gap;
        last_kick = avr->cycle;
    } else if ((avr->flash[avr->pc] | (avr->flash[avr->pc + 1] << 8)) == OPCODE_WDR) {
        uint64_t gap = avr->cycle - last_kick;
        if (gap > stats.max_kick_gap) stats.max_kick_gap = (uint32_t)gap;
        last_kick = avr->cycle;
    }
}

/* Advance the device by `us` microseconds (less if the host is not reading: no byte is
 * ever dropped). Returns the cycles actually run. */
uint64_t tsim_run_us(uint32_t us) {
    pty_io();
    if (to_host_len > TX_HIGH) return 0;
    uint64_t start = avr->cycle, end = start + (uint64_t)us * (F_CPU / 1000000UL);
    uint64_t next_feed = start;
    uart_8n1();
    while (avr->cycle < end) {
        if (avr->cycle >= next_feed) {
            feed_uart();
            next_feed = avr->cycle + 160; /* every 10 us: one byte time at 1 Mbaud */
        }
        watch_cpu();
        int st = avr_run(avr);
        if (st == cpu_Done || st == cpu_Crashed) {
            fprintf(stderr, "harness: the device stopped (state %d)\n", st);
            return avr->cycle - start;
        }
    }
    pty_io();
    return avr->cycle - start;
}

/* The program counter (a byte address), for a profile by sampling. */
uint32_t tsim_pc(void) { return avr->pc; }
