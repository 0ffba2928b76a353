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

# nv-demo --backend pulse_streamer: the demo's scenario (demo.yaml, passed before this file) on
# the Pulse Streamer driver on its simulated device (transport simulated: a simulated Pulse
# Streamer plays the compiled sequences, the counts come from a simulated sample for what was
# played). nv-demo gives the driver the scenario's true temperature
# (simulated_trajectory_waypoints) and time scale.
#
# What a device needs that the paper's timing lacks: the localisation's first Ramsey stages put
# pulse centres 16-33 ns apart (search range [300, 310] K), so the pulses are 10 ns (a 50 MHz
# Rabi drive, a fast I/Q settle and hold), and the source (fixed at the resonance at 305 K)
# reaches the search range by phase advance (max_detuning_hz 15 MHz: 0.3 of the Rabi frequency;
# pulses at that offset from the carrier lose fidelity on a real rig, which the simulated
# device does not model: docs/pulse_streamer.md, section 4d).
/**/nv_pulse_streamer:
  ros__parameters:
    transport: "simulated"
    simulated_seed: 11
    rabi_frequency_hz: 50.0e+6
    iq_settle_s: 2.0e-9
    iq_hold_s: 2.0e-9
    max_detuning_hz: 15.0e+6
/**/nv_sequencer:
  ros__parameters:
    # The target of demo.yaml's run (protocol auto at the paper's timing: QSP d = 3 at
    # t = 1.108 T2*), so that its step is 1.5 fringe periods of the target here too; with 10
    # ns pulses auto would choose d = 7 (rate gain 1.079 over Ramsey), a narrower fringe
    # that the scenario's 0.26 K step would alias.
    protocol: "qsp"
    depth: 3
    t_over_t2star: 1.108
    t_p_s: 10.0e-9
    # the driver's shortest tau here: a 10 ns pulse and the 2 + 2 ns I/Q settle and hold
    min_tau_s: 14.0e-9
    search_low_k: 300.0
    search_high_k: 310.0
/**/nv_estimator:
  ros__parameters:
    prior_low_k: 300.0
    prior_high_k: 310.0
