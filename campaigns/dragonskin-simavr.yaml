# A short campaign on the compiled firmware: the ELF of firmware/ under libsimavr, fed by
# the Dragon Skin twin (docs/firmware.md, section 7). Device time is real time here, so a
# trial takes as long as on the tank. Build first: make firmware harness.
# For the real rig, change rig.port to the board (e.g. /dev/ttyACM0) and calibrate the load
# cell (docs/firmware.md, section 6).
name: dragonskin-simavr
tentacle:
  material: dragonskin      # f0 = 3.2 Hz
  length_mm: 220
rig:
  port: "simavr://dragonskin?seed=1"
  baud: 1000000             # 16 MHz / 16: exact on the ATmega328P
  sample_rate_hz: 1000
  calibration:
    pressure: {adc_bits: 10}  # the ATmega328P's ADC
  timeouts: {read_s: 1.0}   # a busy computer may run the simulation slower than real time
  limits:
    max_amplitude_deg: 35
    max_frequency_hz: 8
    max_speed_deg_s: 720
search_space:
  frequency: {min: 0.3, max: 1.5, unit: ratio}
  amplitude_deg: {values: [10, 20, 30]}
objective: {metric: twi, direction: maximize}
optimiser:
  acquisition: ei_plus
  exploration_ratio: 0.8
  initial_design: 3
  seed: 0
protocol:
  tare: true
  settle_s: 0.5
  warmup_cycles: 2
  measured_cycles: 4
  rest_s: 0.5
estimator:
  checkpoint: dragonskin-affine
budget:
  max_trials: 6
failure_budget: {max_consecutive: 3, max_total: 6, retries: 1}
