# Copyright 2026 The NV Thermometry Suite Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

# Hardware configuration of a Pulse Streamer 8/2 NV set-up: a ROS 2 parameter file for
#   ros2 run nv_pulse_streamer nv-pulse-streamer --ros-args --params-file <this file>
# read by the ROS-free compiler too (nv_pulse_streamer.config.load_config). Wiring,
# calibration and what each value means: docs/pulse_streamer.md. Times in seconds, whole ns.
/**:
  ros__parameters:
    # The device (transport "device") or a simulated device and sample (transport "simulated":
    # a dry run without hardware).
    address: "192.168.1.100"
    transport: "device"
    # The photon counter ("module:Class" of a nv_pulse_streamer.device.Counter, built as
    # Class(config)): your time tagger or DAQ adapter (docs/pulse_streamer.md, "The counter").
    # Needed with transport "device"; unused by "simulated".
    counter_class: ""
    # Digital outputs 0..7 and analog outputs 0, 1 (the source's I and Q inputs).
    laser_channel: 0
    mw_switch_channel: 1
    counter_gate_channel: 2
    sync_channel: 3
    i_channel: 0
    q_channel: 1
    # Programmed edge -> effect at the sample (measure them: docs/pulse_streamer.md).
    laser_delay_s: 0.0
    mw_switch_delay_s: 0.0
    counter_gate_delay_s: 0.0
    sync_delay_s: 0.0
    iq_delay_s: 0.0
    # Microwave pulses: "amplitude" (beta in t_p, amplitude scaled) or "duration".
    pulse_mode: "amplitude"
    rabi_frequency_hz: 10.0e+6
    rabi_amplitude_v: 0.5
    amplitude_limit_v: 0.5
    iq_phase_sign: 1
    iq_settle_s: 20.0e-9
    iq_hold_s: 10.0e-9
    # The source's carrier; programs within max_detuning_hz of it are played by phase advance.
    mw_source_frequency_hz: 2856536282.0
    max_detuning_hz: 2.0e+6
    laser_mw_guard_s: 0.0
    # The counter gate inside the readout window (gate_length_s 0: to the window's end).
    gate_start_s: 0.0
    gate_length_s: 0.0
    sync_pulse_s: 10.0e-9
    # Device limits of the Pulse Streamer 8/2.
    min_digital_pulse_s: 2.0e-9
    min_analog_segment_s: 8.0e-9
    max_sequence_steps: 2000000
