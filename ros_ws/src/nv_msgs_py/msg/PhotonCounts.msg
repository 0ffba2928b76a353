# A batch of photon counts: `shots` repetitions of one pulse program, summarised by the histogram
# of photons per shot. The producing program is embedded, so every batch is self-describing.

# stamp: when the batch was published (ROS time); frame_id: the sensor that produced it.
std_msgs/Header header
# The pulse program that produced this batch (a copy of the program as received).
PulseProgram program
# Identifier of the backend process that produced the batch, new at every start of the backend
# (e.g. a UUID). With batch_seq it tells a restart (new id, batch_seq from 0 again) from lost
# batches (same id, a gap in batch_seq).
string backend_instance_id
# Sequence number of this batch from this backend instance, starting at 0 and increasing by one
# per batch.
uint64 batch_seq
# Number of shots in the batch; equals the sum of count_histogram.
uint64 shots
# count_histogram[k] is the number of shots that gave exactly k photons (k = 0, 1, 2, ...).
uint64[] count_histogram
# Total number of photons in the batch, sum over k of k * count_histogram[k].
uint64 total_photons
# Lab time (seconds on the experiment clock, from its start) when the first shot began.
float64 lab_time_start_s
# Lab time (seconds on the experiment clock, from its start) when the last shot ended.
float64 lab_time_end_s
