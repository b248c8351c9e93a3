/* Build-time constants of the reference firmware (docs/firmware.md explains each). */
#ifndef TENTACLE_CONFIG_H
#define TENTACLE_CONFIG_H

#define PROTOCOL_VERSION 2
#ifdef TENTACLE_ROBOT
/* The robot build (build/tentacle-robot.elf, docs/firmware.md "The robot build"): three
 * servo outputs playing the same wave (D9 in hardware, D10 and D11 in software from the
 * same compare match) and the position channel from a draw-wire sensor on A4. */
#define FIRMWARE_ID "tentacle-avr 2.0 m328p robot; 3 servos, position A4"
#define CAPABILITIES 0x1F /* the tank's four and bit 4: the position channel */
#define SERVOS 3
/* The draw-wire potentiometer across AVcc: 0 V at its zero, AVcc at its full stroke. */
#ifndef POSITION_FULL_SCALE_MM
#define POSITION_FULL_SCALE_MM 2000
#endif
#else
#define FIRMWARE_ID "tentacle-avr 2.0 m328p; load cell HX711 80 Hz, held"
/* IDENTIFY capabilities: wave shapes, sync output, e-stop input, stall detection (no
 * position channel: DATA position is INT32_MIN); one servo output. */
#define CAPABILITIES 0x0F
#define SERVOS 1
#endif
#define POSITION_NOT_AVAILABLE ((int32_t)0x80000000UL)
#define ADC_BITS 10
/* Four 104 us conversions per sample would fit 2 kHz, but with v2's 31-byte DATA frames a
 * flood of host bytes at 2 kHz starves the main loop until the chip watchdog resets it
 * (docs/firmware.md, "Under a flood"): 1500 Hz keeps a margin. */
#define MAX_RATE_HZ 1500
#define BOOT_RATE_HZ 1000
#define WATCHDOG_US 1000000UL
/* 1 000 000 baud is 16 MHz / (8 * 2) exactly (U2X): no baud-rate error at all. */
#define BAUD 1000000UL

/* Servo: a digital servo refreshed every 3 ms (333 Hz); 1500 us at neutral and
 * 1000 us per 90 degrees (500..2500 us over +-90). An analogue hobby servo needs
 * SERVO_FRAME_US 20000. */
#ifndef SERVO_FRAME_US
#define SERVO_FRAME_US 3000
#endif
#define SERVO_CENTER_US 1500
#define SERVO_US_PER_90DEG 1000
#define SERVO_MIN_US 500
#define SERVO_MAX_US 2500

/* Servo potentiometer (the wiper brought out, docs/firmware.md): ADC counts at -90 and
 * +90 degrees, measured once per servo; readings outside the valid window mean "no
 * wiper wired" and are sent as MEAS_NOT_AVAILABLE. */
#define POT_COUNTS_MINUS90 102
#define POT_COUNTS_PLUS90 921
#define POT_VALID_MIN 20
#define POT_VALID_MAX 1003
#define MEAS_NOT_AVAILABLE 0xFFFF

/* A servo stall (ERROR STALL): while a wave plays, the measured angle more than this far
 * from the commanded one on every sample for this long (docs/protocol.md, "Stall"). */
#define STALL_COUNTS 171 /* 15.0 degrees */
#define STALL_MS 250

#endif
