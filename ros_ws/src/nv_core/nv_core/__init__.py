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
nv_core: ROS-free physics and mathematics of closed-loop NV thermometry.

Modules, one idea each: :mod:`~nv_core.parameters` (sensor parameters),
:mod:`~nv_core.transduction` (r(T), B0, omega_q, kappa), :mod:`~nv_core.decoherence`
(Lindblad model and exact free-evolution maps), :mod:`~nv_core.programs` (pulse programs),
:mod:`~nv_core.response` (z(T), dz/dT), :mod:`~nv_core.information` (Fisher information,
cycle times, gains), :mod:`~nv_core.photons` (photon-count readout),
:mod:`~nv_core.control` (optimal angles), :mod:`~nv_core.angle_table` (storage and lookup
of optimal angles, the shipped table), :mod:`~nv_core.analysis` (robustness and the paper's
physics checks), :mod:`~nv_core.paper` (package: reproduction of the paper's tables, the
``nv-core-paper`` command).

Importing :mod:`nv_core` loads no numpy (the submodules do). :mod:`~nv_core.threads` limits
BLAS to one thread per process (threadpoolctl); every entry point calls it once.
"""

__version__ = '0.1.0'
