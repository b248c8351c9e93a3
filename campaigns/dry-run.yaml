# The dry run: a short campaign on the simulated Dragon Skin rig (what `make demo` runs).
# Device time on the simulator is virtual, so the waits are skipped and a trial costs only
# the computer's time; the shape comes from the shipped frozen estimator, as on hardware.
name: dry-run
tentacle:
  material: dragonskin      # f0 = 3.2 Hz (the paper's value)
  length_mm: 220
rig:
  port: "sim://dragonskin?seed=1"
  sample_rate_hz: 500
  limits:
    max_amplitude_deg: 35
    max_frequency_hz: 8
    max_speed_deg_s: 720    # 4*A*f: the servo cannot follow 30 deg past about 6 Hz
search_space:
  frequency: {min: 0.1, max: 1.5, unit: ratio}   # f/f0
  amplitude_deg: {values: [10, 20, 30]}
objective: {metric: twi, direction: maximize}
twi: {field: angle, frame: lab}   # the TWI of the tangent angle in the lab frame (the project's definition)
optimiser:
  acquisition: ei_plus
  exploration_ratio: 0.8
  initial_design: 4
  seed: 7
protocol:
  tare: true
  settle_s: 0
  warmup_cycles: 2
  measured_cycles: 6
  rest_s: 0
estimator:
  checkpoint: dragonskin-affine
budget:
  max_trials: 16
failure_budget: {max_consecutive: 3, max_total: 6, retries: 1}
