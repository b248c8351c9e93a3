# The paper's static swimming (Fig. 6): the robot on its rod, 1 to 7 Hz in steps of 1 Hz at
# 20 deg, in that order (no model: acquisition `grid`); the tip deflection of the sensorised
# tentacle, from the tank-trained estimator. The controller is offset A/2 (10 deg at 20 deg).
name: robot-static-sweep
tentacle:
  material: dragonskin
  length_mm: 220
rig:
  port: "sim://dragonskin?seed=1&robot=static"
  sample_rate_hz: 1000
  limits:
    max_amplitude_deg: 35
    max_frequency_hz: 8
    max_speed_deg_s: 720
robot:
  configuration: static
  tentacles: 3
  offset_fraction: 0.5           # the paper's "offset A/2"
  servo_max_speed_deg_s: 600     # 4 * 20 deg * 7 Hz = 560 deg/s: the whole sweep plays
search_space:
  frequency: {min: 1, max: 7, unit: hz}
  amplitude_deg: {values: [20]}
objective: {metric: tip_deflection, direction: maximize}
twi: {field: angle, frame: lab}
optimiser:
  acquisition: grid
  seed: 0
  sweep:
    frequency_start: 1
    frequency_stop: 7
    frequency_step: 1
    amplitude_deg: [20]
protocol:
  tare: true
  settle_s: 2
  warmup_cycles: 2
  measured_cycles: 10
  rest_s: 5
estimator:
  checkpoint: dragonskin-affine
budget:
  max_trials: 7
failure_budget: {max_consecutive: 3, max_total: 5, retries: 2}
