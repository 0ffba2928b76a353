# The demo scenario of nv-demo (make demo): passed after nv_suite.yaml to every node of the
# suite, and read by nv-demo itself (its own section /**/nv_demo). Lab time in seconds.
#
# The sample starts 0.5 K below the programmed working point (305.0 K), holds while the loop
# localises the fringe, ramps through the hydrogel transition (T_c = 305.15 K) from 304.5 to
# 305.9 K at 0.01 K/s, holds, then steps down by 0.26 K (about 1.5 fringe periods of the d = 3
# target: a step by a whole number of periods would look like no step to a single-fringe
# program) and holds again.
/**/nv_sim_backend:
  ros__parameters:
    seed: 11
    # lab seconds per wall second
    time_scale: 3.0
    # t0, T0, t1, T1, ... [s, K]: linear between, a repeated time is a step. The ramp is
    # 0.01 K/s: the estimator's drift for it keeps the localisation's posterior narrow
    # enough to hand over to the target (a faster ramp needs a larger drift, and the short
    # Ramsey stages then cannot narrow the posterior below the target's fringe window)
    trajectory_waypoints: [0.0, 304.5, 30.0, 304.5, 170.0, 305.9, 195.0, 305.9, 195.0, 305.64]
/**/nv_sequencer:
  ros__parameters:
    protocol: auto
    operating_temperature_k: 305.0
    # 2 x 10^4 shots per batch: ~90 ms of lab time, ~33 batches per wall second at
    # time_scale 3 (a larger time_scale makes a wall-time delay of the loop a larger lab-time
    # lag: at 0.01 K/s, 1 s wall is 0.03 K at 3, a third of the target's fringe window)
    shots: 20000
/**/nv_estimator:
  ros__parameters:
    # nv-demo replaces it by nv_core.inference.recommended_drift_k2_per_s for the steepest
    # segment of the trajectory and the target program's information rate
    drift_k2_per_s: 2.0e-6
/**/nv_demo:
  ros__parameters:
    # lab time of the run (the last waypoint is at 195 s)
    lab_duration_s: 225.0
    # the run stops after this much wall time even if the lab time is not reached
    wall_timeout_s: 240.0
