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
# Ratio of info_per_second to that of a phase-optimized Ramsey program at the same temperature.
float64 gain_over_ramsey
# Cramer-Rao bound on the variance after the shots used, 1 / (N * info_photon_per_shot), in K^2.
float64 cramer_rao_variance_k2
# Posterior variance of the temperature after the same shots, in K^2.
float64 posterior_variance_k2
