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
The closed loop of the sequencer: keep the working point on the estimate, localise the fringe.

:mod:`~nv_core.closed_loop.fringe` (the fringe window of a program, where z(T) is monotonic:
:func:`fringe_window_k`, :func:`fringe_width_k`; :func:`retune_program` to a new working
point), :mod:`~nv_core.closed_loop.config` (:class:`LoopConfig`, the loop's parameters, and
the localisation ladder tau_k = tau_0 rho^k: :func:`first_stage_tau_s`,
:func:`schedule_taus`) and :mod:`~nv_core.closed_loop.controller` (:class:`LoopController`,
the state machine: retune rule, lost lock, localisation), :mod:`~nv_core.closed_loop.design`
(the localisation by experiment design); :mod:`~nv_core.closed_loop.simulate`
(:func:`simulate_loop`: the loop as the nodes run it, sensor, filter and controller, ROS-free;
:class:`LoopRun`) and :mod:`~nv_core.closed_loop.cli` (``python -m nv_core.closed_loop
simulate``).
"""

from nv_core.closed_loop.config import first_stage_tau_s, LoopConfig, schedule_taus
from nv_core.closed_loop.controller import LoopController, STATES
from nv_core.closed_loop.fringe import (fringe_width_k, fringe_window_k, PHASE_PROTOCOLS,
                                        retune_program)
from nv_core.closed_loop.simulate import LoopRun, simulate_loop

__all__ = ['first_stage_tau_s', 'fringe_width_k', 'fringe_window_k', 'LoopConfig',
           'LoopController', 'LoopRun', 'PHASE_PROTOCOLS', 'retune_program', 'schedule_taus',
           'simulate_loop', 'STATES']
