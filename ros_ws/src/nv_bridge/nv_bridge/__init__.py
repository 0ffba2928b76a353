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
The ROS side shared by every node of the NV thermometry suite.

- :mod:`nv_bridge.from_msg`: messages -> plain dicts (duck-typed, ROS-free, so an MCAP replay
  without rclpy uses the same code) and the validation of a received program or count batch;
- :mod:`nv_bridge.to_msg`: dicts and nv_core values -> the five ``nv_msgs_py`` messages;
- :mod:`nv_bridge.node_runtime`: parameters, ``--help``, health on ``/diagnostics``, the main
  loop;
- :mod:`nv_bridge.backend_parameters`, :mod:`nv_bridge.backend_node`: what every backend node
  shares (limits, ``program_sources``, program answers, batch messages);
- :mod:`nv_bridge.program_sources`: whose programs a backend runs (ROS-free rules);
  :mod:`nv_bridge.publisher_gid`: a subscription that gives each message's publisher GID.

No node package imports another node package: what they share lives here.
"""
