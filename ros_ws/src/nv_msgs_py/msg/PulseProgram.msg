# A pulse program of the NV thermometry suite: one interrogation cycle (initialise, Euler blocks
# separated by free evolution, read out, wait), repeated `shots` times.
#
# It mirrors the plain-dict form of nv_core.programs.PulseProgram.to_dict(). The Euler angles of
# block k (k = 0 .. depth) are (alpha_rad[k], beta_rad[k], gamma_rad[k]); block k is
# U_k = Rz(alpha_k) Rx(beta_k) Rz(gamma_k), U_0 is applied first, and a free evolution of tau_s
# separates consecutive blocks. All three angle arrays have length depth + 1.
#
# A message has no "missing" field, so a zero has a meaning: in tau_s, mw_frequency_hz,
# operating_temperature_k, t_init_s, t_read_s and shots, 0 means UNSET and the program is
# rejected naming that field (a lab-frame program, mw_frequency_hz = 0 in nv_core, cannot be
# sent; a resonant drive is nv_core.programs.resonant_frequency_hz(T)). In t_p_s, t_dead_s and
# t_dose_s, 0 is a value (instantaneous pulses, no dead time, no dose floor: the paper's).
# A receiver reports the first wrong field in the order of this file.

# Protocol names (values of the `protocol` field).
string PROTOCOL_RAMSEY="ramsey"
string PROTOCOL_QSP="qsp"
string PROTOCOL_SPIN_ECHO="spin_echo"
string PROTOCOL_CPMG="cpmg"

# stamp: when the program was issued (ROS time); frame_id: the sensor it is meant for.
std_msgs/Header header
# Label given by the issuing node (free text, e.g. "lock/qsp-d2"); may be empty.
string program_id
# Hex SHA-256 of the canonical JSON of the plain-dict form: two identical programs have the
# same content_hash, so it identifies a program in a recording. Empty if not computed.
string content_hash
# One of the PROTOCOL_* constants above.
string protocol
# Number of free-evolution periods d (the sequence has d + 1 Euler blocks).
uint32 depth
# Duration of each free-evolution period tau, in seconds (> 0; 0 means unset).
float64 tau_s
# Duration of one microwave pulse t_p, in seconds (enters the cycle time only; 0 is allowed).
float64 t_p_s
# First Euler angle alpha_k (z rotation applied last within block k), radians; length depth + 1.
float64[] alpha_rad
# Second Euler angle beta_k (x rotation), radians; length depth + 1.
float64[] beta_rad
# Third Euler angle gamma_k (z rotation applied first within block k), radians; length depth + 1.
float64[] gamma_rad
# Frequency of the microwave drive f_mw, in hertz (free evolution runs in its rotating frame;
# 0 means unset, not the lab frame).
float64 mw_frequency_hz
# Operating temperature the program was designed for, in kelvin (0 means unset).
float64 operating_temperature_k
# Optical initialisation time of one cycle, in seconds (0 means unset).
float64 t_init_s
# Optical readout time of one cycle, in seconds (0 means unset).
float64 t_read_s
# Dead time of one cycle (electronics, waiting), in seconds (0 is allowed).
float64 t_dead_s
# Minimum cycle time imposed by the optical dose (dose floor), in seconds (0: no floor).
float64 t_dose_s
# Number of repetitions of the cycle (shots) requested (0 means unset).
uint32 shots
