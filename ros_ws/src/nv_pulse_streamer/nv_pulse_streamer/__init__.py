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

"""
Hardware backend of the NV thermometry suite for a Swabian Pulse Streamer 8/2.

- :mod:`~nv_pulse_streamer.config`: the hardware configuration (channel map, delays, Rabi
  calibration, device limits), read from a ROS 2 parameter file or a plain dict.
- :mod:`~nv_pulse_streamer.compiler`: pure and ROS-free, ``compile(program, config)`` returns
  the ``pulsestreamer.Sequence`` of one shot (validated for the device).
- :mod:`~nv_pulse_streamer.played`: reads a compiled sequence back (what the device plays).
- :mod:`~nv_pulse_streamer.device`: the transport (``PulseStreamer(ip)``), the counter
  interface and :class:`~nv_pulse_streamer.device.PulseStreamerBackend` (the backend
  interface of :mod:`nv_core.simulation`).
- :mod:`~nv_pulse_streamer.simulated_device`: a simulated Pulse Streamer and counter (no
  hardware).
- :mod:`~nv_pulse_streamer.pulse_streamer_node`: the ``pulse_streamer`` node.
"""
