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
    # The truth (evaluation only) of the batches that end an estimate (the estimator's period):
    # the replay interpolates the others (exact for a constant or linear truth).
    truth_period_s: 0.02
/**/nv_estimator:
  ros__parameters:
    prior_low_k: 295.0
    prior_high_k: 315.0
    credible_level: 0.95
    # An estimate at most every 20 ms of lab time (~1 in 5 batches of 1000 shots, each with
    # every batch before it; 0: every batch): the loop's pace (the backend's 20 ms tick), at a
    # fifth of the suite's cost of an estimate per batch (bench (s)).
    publish_period_s: 0.02
# The recorder's output (the bag directory) is set per namespace by nv-suite (--record DIR:
# DIR/<ns>) and by the launch file (output:=DIR); namespace_filter stays at its default, the
# recorder's own namespace.
/**/nv_recorder:
  ros__parameters:
    flush_period_s: 1.0
    compression: zstd
# The live view (started with nv-suite --live, nv-demo --live, the launch file's live:=true):
# the namespace's topics over the Foxglove WebSocket protocol. 127.0.0.1:8765 is the Foxglove
# app's default connection, reachable from this host only (another PC: an ssh tunnel, or
# address 0.0.0.0 on a network you trust: the server has no authentication).
/**/nv_live:
  ros__parameters:
    address: 127.0.0.1
    port: 8765
