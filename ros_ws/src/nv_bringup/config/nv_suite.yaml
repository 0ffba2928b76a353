# Parameters of the NV thermometry suite's nodes, read by every node of every sensor stack
# (ros2 launch nv_bringup nv_suite.launch.py, and the pip-only nv-suite): the /**/ keys match
# the node in any namespace. A file passed after it (nv-suite --params-file) wins; a key such as
# /nv2/nv_sim_backend in it sets one sensor only. The list of nodes is nv_bringup/suite.py.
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
    # Only the sequencer of this namespace may send programs (['*']: any sender).
    program_sources: [nv_sequencer]
/**/nv_estimator:
  ros__parameters:
    prior_low_k: 295.0
    prior_high_k: 315.0
    credible_level: 0.95
# The recorder's output (the bag directory) is set per namespace by nv-suite (--record DIR:
# DIR/<ns>) and by the launch file (output:=DIR); namespace_filter stays at its default, the
# recorder's own namespace.
/**/nv_recorder:
  ros__parameters:
    flush_period_s: 1.0
    compression: zstd
