# The backend's verdict on a received pulse program: accepted, or rejected with the reason.

# stamp: when the verdict was given (ROS time); frame_id: the sensor.
std_msgs/Header header
# program_id of the program judged, as received.
string program_id
# content_hash of the program judged, as received (may be empty for a malformed program).
string content_hash
# True if the program was accepted and will be run.
bool accepted
# Name of the offending field for a rejected program (e.g. "tau_s"); empty if accepted.
string field
# Human-readable reason for a rejection (the validation error message); empty if accepted.
string reason
