/* Build-time constants of the reference firmware (docs/firmware.md explains each). */
#ifndef TENTACLE_CONFIG_H
#define TENTACLE_CONFIG_H

#define FIRMWARE_ID "tentacle-avr 1.0 m328p; load cell HX711 80 Hz, held"
#define PROTOCOL_VERSION 1
#define ADC_BITS 10
#define MAX_RATE_HZ 2000   /* four 104 us conversions per sample fit 500 us */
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

/* A servo fault: the measured angle more than this far from the goal for this long. */
#define SERVO_FAULT_COUNTS 512          /* 45 degrees */
#define SERVO_FAULT_SAMPLES_MS 500

#endif
