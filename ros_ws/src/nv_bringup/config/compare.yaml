# The comparison run of nv-demo --compare: passed after nv_suite.yaml to every node, and read
# by nv-demo itself (/**/nv_demo_compare). For each setting of nv_core.comparison.SETTINGS
# (d = 3 at t_ovh = 2.3 us, d = 10 at 100 us, d = 10 under a 1 ms dose floor) one suite run at
# a fixed true temperature: the loop localises, then Ramsey and QSP segments alternate, each
# for the same number of batches (the same lab time); the gain is the ratio of the posterior
# precision growth rates (var_Ramsey / var_QSP at equal lab time).
/**/nv_sim_backend:
  ros__parameters:
    seed: 5
    true_temperature_k: 305.0
/**/nv_sequencer:
  ros__parameters:
    operating_temperature_k: 305.0
    localise: true
/**/nv_estimator:
  ros__parameters:
    drift_k2_per_s: 0.0
/**/nv_demo_compare:
  ros__parameters:
    # shots per batch (~500 detected photons per batch)
    shots: 20000
    # batches per segment (~2e4 photons: ~1 % statistical error per segment)
    segment_batches: 40
    # Ramsey/QSP pairs of segments per setting
    pairs: 4
    # wall batches per second (sets each setting's time_scale from its cycle time)
    batches_per_wall_s: 80.0
    # wall time limit per setting [s]
    wall_timeout_s: 120.0
