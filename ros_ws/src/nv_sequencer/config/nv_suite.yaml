# Parameters of the NV thermometry suite's nodes (ros2 launch nv_sequencer nv_suite.launch.py).
/**/nv_sequencer:
  ros__parameters:
    period_s: 1.0
    protocol: auto
    operating_temperature_k: 305.0
    shots: 1000
    closed_loop: true
/**/nv_sim_backend:
  ros__parameters:
    true_temperature_k: 305.0
    seed: 0
/**/nv_estimator:
  ros__parameters:
    prior_low_k: 295.0
    prior_high_k: 315.0
    credible_level: 0.95
