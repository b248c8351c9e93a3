# The paper's experiment on the Dragon Skin twin: maximise the TWI over f/f0 and amplitude
# with expected-improvement-plus at an exploration ratio of 0.8 (MATLAB bayesopt's recipe).
# For the real rig, change rig.port to the serial device (e.g. /dev/ttyACM0) and see
# docs/quickstart-real-rig.md.
name: dragonskin
tentacle:
  material: dragonskin      # f0 = 3.2 Hz
  length_mm: 220
  root_diameter_mm: 24
rig:
  port: "sim://dragonskin?seed=1"
  baud: 1000000
  sample_rate_hz: 1000
  limits:
    max_amplitude_deg: 35
    max_frequency_hz: 8
    max_speed_deg_s: 720
search_space:
  frequency: {min: 0.1, max: 1.5, unit: ratio}
  amplitude_deg: {values: [10, 20, 30]}
objective: {metric: twi, direction: maximize}
twi: {field: angle, frame: lab}   # the TWI of the tangent angle in the lab frame (the project's definition)
optimiser:
  acquisition: ei_plus
  exploration_ratio: 0.8
  initial_design: 4
  seed: 0
protocol:
  tare: true
  settle_s: 2
  warmup_cycles: 2
  measured_cycles: 10
  rest_s: 5
estimator:
  checkpoint: dragonskin-affine
budget:
  max_trials: 30
  max_hours: 10
failure_budget: {max_consecutive: 3, max_total: 10, retries: 1}
