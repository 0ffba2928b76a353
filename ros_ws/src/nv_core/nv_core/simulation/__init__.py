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
The backend interface a hardware driver also implements, and the simulated NV sensor.

:mod:`~nv_core.simulation.backend` (the interface :class:`Backend`, :class:`BackendLimits`,
:class:`ArmReport`, :class:`Batch`, the interlock :func:`apply_limits`),
:mod:`~nv_core.simulation.trajectories` (true-temperature trajectories),
:mod:`~nv_core.simulation.sensor` (:class:`SimulatedSensor`, :class:`Imperfections`) and
:mod:`~nv_core.simulation.cli` (``python -m nv_core.simulation sample``).
"""

from nv_core.simulation.backend import (apply_limits, ArmReport, Backend, BackendLimits, Batch,
                                        DUTY_POLICIES, microwave_duty, optical_duty,
                                        ProgramRateLimiter)
from nv_core.simulation.sensor import EFFICIENCY_DRIFTS, Imperfections, SimulatedSensor
from nv_core.simulation.trajectories import (ConstantTrajectory, ExternalTrajectory,
                                             make_trajectory, RampTrajectory,
                                             RandomWalkTrajectory, SinusoidTrajectory,
                                             StepTrajectory, TemperatureTrajectory,
                                             TRAJECTORIES)

__all__ = ['apply_limits', 'ArmReport', 'Backend', 'BackendLimits', 'Batch', 'DUTY_POLICIES',
           'microwave_duty', 'optical_duty', 'ProgramRateLimiter', 'EFFICIENCY_DRIFTS',
           'Imperfections', 'SimulatedSensor', 'ConstantTrajectory', 'ExternalTrajectory',
           'make_trajectory', 'RampTrajectory', 'RandomWalkTrajectory', 'SinusoidTrajectory',
           'StepTrajectory', 'TemperatureTrajectory', 'TRAJECTORIES']
