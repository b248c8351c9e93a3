# The paper's Fig. 7: the three-tentacle robot swimming free along its guiding strings, swept
# over 1 to 7 Hz at 20 deg and at 30 deg (acquisition `grid`, in this order), its swimming
# speed from the position channel. The robot's servos cannot play 4 * A * f above 600 deg/s:
# 30 deg stops at 4 Hz (4 * 30 deg * 5 Hz = 600 deg/s is on the limit, which the rig's guard
# refuses too; `tentacle check` refuses a grid setting above it). `tentacle results plot
# robot-free-sweep` draws fig7 (docs/figures.md). As robot-free-swim.yaml otherwise.
name: robot-free-sweep
tentacle:
  material: dragonskin
  length_mm: 220
rig:
  port: "sim://dragonskin?seed=1&robot=free"
  sample_rate_hz: 1000
  limits:
    max_amplitude_deg: 35
    max_frequency_hz: 8
    max_speed_deg_s: 720
robot:
  configuration: free
  tentacles: 3
  offset_fraction: 0.5           # the paper's "offset A/2"
  servo_max_speed_deg_s: 600     # 4 * 30 deg * 5 Hz
  position_mm_per_count: 0.1
  accelerate_s: 2
search_space:
  frequency: {min: 1, max: 7, unit: hz}
  amplitude_deg: {values: [20, 30]}
objective: {metric: swim_speed, direction: maximize}
optimiser:
  acquisition: grid
  seed: 0
  grid:
    - {frequency: 1, amplitude_deg: 20}
    - {frequency: 2, amplitude_deg: 20}
    - {frequency: 3, amplitude_deg: 20}
    - {frequency: 4, amplitude_deg: 20}
    - {frequency: 5, amplitude_deg: 20}
    - {frequency: 6, amplitude_deg: 20}
    - {frequency: 7, amplitude_deg: 20}
    - {frequency: 1, amplitude_deg: 30}
    - {frequency: 2, amplitude_deg: 30}
    - {frequency: 3, amplitude_deg: 30}
    - {frequency: 4, amplitude_deg: 30}
protocol:
  tare: true
  settle_s: 2
  warmup_cycles: 2
  measured_cycles: 20            # at 7 Hz the last 8 begin after robot.accelerate_s
  rest_s: 5
estimator:
  checkpoint: dragonskin-affine
budget:
  max_trials: 11
failure_budget: {max_consecutive: 3, max_total: 5, retries: 1}
