# Fisher-information figures of merit of the current program at the current estimate.

# stamp: time of the estimate they refer to (ROS time); frame_id: the sensor.
std_msgs/Header header
# content_hash of the program these diagnostics describe.
string content_hash
# Temperature at which the information is evaluated (the current estimate), in kelvin.
float64 temperature_k
# Fisher information per shot of a binary (thresholded) readout, in 1/K^2.
float64 info_binary_per_shot_k2
# Fisher information per shot of the photon-counting readout, in 1/K^2.
float64 info_photon_per_shot_k2
# Fisher information per second of lab time (photon readout, duty cycle included), in 1/(K^2 s).
float64 info_per_second_k2_s
# Fisher information per detected photon, in 1/K^2.
float64 info_per_photon_k2
# Temperature sensitivity eta_T = 1 / sqrt(info_per_second), in K/sqrt(Hz).
float64 eta_t_k_sqrt_hz
# Fraction of the cycle time spent in free evolution (0 .. 1).
float64 duty_cycle
# Ratio of info_per_second to that of the phase-optimized Ramsey program at the same
# temperature under the same overhead (same t_init, t_read, t_dead, t_dose, t_p and drive;
# its tau and readout phase maximise the information per second).
float64 gain_over_ramsey
# Cramer-Rao bound on the variance after the shots used, 1 / (sum over the batches used of
# shots x photon information per shot at temperature_k), in K^2 (inf before any data).
float64 cramer_rao_variance_k2
# Posterior variance of the temperature after the same shots, in K^2.
float64 posterior_variance_k2
# Efficiency of the estimate, cramer_rao_variance_k2 / posterior_variance_k2 (1: at the
# Cramer-Rao bound; 0 before any data).
float64 efficiency
# Number of shots whose information makes up cramer_rao_variance_k2 (those of the estimate).
uint64 shots_used
