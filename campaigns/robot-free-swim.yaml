# The three-tentacle robot swimming free along its guiding strings (the paper's Fig. 7):
# Bayesian optimisation of the swimming speed over frequency and amplitude, 20 trials. The
# controller is offset A/2 (robot.offset_fraction); the robot's servos cannot play
# 4 * A * f above 600 deg/s (30 deg not reachable beyond 5 Hz), so the space above that curve
# is never proposed. The speed is the slope of the position channel over the measured cycles
# that begin 2 s after the wave's start (robot.accelerate_s: the body has reached its speed).
name: robot-free-swim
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
  offset_fraction: 0.5           # the paper's "offset A/2": each wave swings -A/2 .. 3A/2
  servo_max_speed_deg_s: 600     # 4 * 30 deg * 5 Hz
  position_mm_per_count: 0.1
  accelerate_s: 2
search_space:
  frequency: {min: 1, max: 7, unit: hz}
  amplitude_deg: {min: 10, max: 30}
objective: {metric: swim_speed, direction: maximize}
optimiser:
  acquisition: ei_plus
  exploration_ratio: 0.8
  initial_design: 4
  seed: 0
protocol:
  tare: true
  settle_s: 2
  warmup_cycles: 2
  measured_cycles: 20            # at 7 Hz the last 8 begin after robot.accelerate_s
  rest_s: 5
estimator:
  checkpoint: dragonskin-affine
budget:
  max_trials: 20
failure_budget: {max_consecutive: 3, max_total: 5, retries: 1}
