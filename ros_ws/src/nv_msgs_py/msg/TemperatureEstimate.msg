# The estimator's posterior over the temperature after the batches received so far.
# The headline value is also published as sensor_msgs/Temperature (in degrees Celsius) for
# generic ROS tools; this message carries the full summary in kelvin.

# stamp: time of the last batch used (ROS time); frame_id: the sensor.
std_msgs/Header header
# Posterior mean of the temperature, in kelvin.
float64 mean_k
# Posterior standard deviation of the temperature, in kelvin.
float64 std_k
# Posterior mode (maximum a posteriori temperature), in kelvin.
float64 mode_k
# Number of separated modes of the posterior (the response is periodic in temperature, so
# the data can leave several candidate temperatures); 1 for a unimodal posterior.
uint32 modes
# Probability mass of the most probable mode (0 .. 1); mean_k, std_k and the credible
# interval are those of the full posterior, all modes together.
float64 main_mode_probability
# Probability mass of the credible interval, e.g. 0.95.
float64 credible_level
# Lower bound of the credible interval, in kelvin.
float64 credible_low_k
# Upper bound of the credible interval, in kelvin.
float64 credible_high_k
# Lower bound of the outer credible interval (equal-tailed, probability 0.999), in kelvin:
# where the temperature lies but for 1e-3; the sequencer hands over to its target only when
# the target's fringe window holds it. Added after the first release: NaN in estimates read
# from older recordings.
float64 outer_low_k
# Upper bound of the outer credible interval (probability 0.999), in kelvin.
float64 outer_high_k
# Number of shots used by the estimate since the filter was (re)started.
uint64 shots_used
# Lab time covered by those shots, in seconds.
float64 lab_time_used_s
# content_hash of the last program whose counts entered the estimate.
string content_hash
