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

r"""
True-temperature trajectories of the simulated sample, evaluated at lab time.

Each trajectory maps lab time t [s] to the true temperature T(t) [K]; choose one by name with
:func:`make_trajectory` (the registry :data:`TRAJECTORIES`):

* ``constant`` (temperature_k): T(t) = T_0;
* ``ramp`` (temperature_k, rate_k_per_s, start_s): T(t) = T_0 + r (t - t_0);
* ``step`` (temperature_k, step_at_s, step_to_k): T_0 for t < t_s, T_1 for t >= t_s;
* ``sinusoid`` (temperature_k, amplitude_k, period_s, phase_rad):
  T(t) = T_0 + A sin(2 pi t / P + phi);
* ``random_walk`` (temperature_k, diffusion_k2_per_s, rng, start_s): T(t) = T_0 + W(t - t_0),
  W a Brownian motion with Var W(t) = 2 D t, D [K^2/s];
* ``external`` (temperature_k, the initial value): the last value set at a lab time <= t;
* ``piecewise`` (waypoints: (t_i, T_i) pairs, times non-decreasing): linear between
  consecutive waypoints, T_0 before the first, the last T after the last; a time given twice
  is a step (T jumps there to the second value: the later waypoint holds from that time on).

The random walk draws its increments from the generator passed in (required), W(t') - W(t) ~
Normal(0, 2 D (t' - t)), and must be evaluated at non-decreasing times (as a lab clock does);
the same time twice gives the same value. The external trajectory is driven by
:meth:`ExternalTrajectory.set_temperature` (e.g. from a topic). Every value must stay a finite
temperature > 0 K, else :class:`~nv_core.errors.SimulationError` (field ``'temperature_k'``).
"""

import abc
import bisect
import math
from typing import Dict, Sequence, Tuple, Type

import numpy as np
from nv_core.checks import real_number
from nv_core.errors import SimulationError, UnknownOptionError


def _real(name: str, value, *, positive: bool = False, nonnegative: bool = False) -> float:
    return real_number(name, value, SimulationError, positive=positive,
                       nonnegative=nonnegative)


def _temperature(value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise SimulationError('temperature_k', f'the trajectory reached {value!r} K; expected '
                              'a finite temperature > 0 K')
    return value


class TemperatureTrajectory(abc.ABC):
    """A true temperature T(t) [K] as a function of lab time t [s]."""

    #: Registry name of the kind.
    kind = ''

    def temperature_k(self, lab_time_s: float) -> float:
        """Return T at lab time ``lab_time_s`` [K] (checked finite and > 0)."""
        return _temperature(float(self._value(_real('lab_time_s', lab_time_s))))

    @abc.abstractmethod
    def _value(self, t: float) -> float:
        """Return T(t) unchecked."""


class ConstantTrajectory(TemperatureTrajectory):
    """T(t) = T_0."""

    kind = 'constant'

    def __init__(self, temperature_k: float) -> None:
        self.temperature0_k = _temperature(_real('temperature_k', temperature_k, positive=True))

    def _value(self, t: float) -> float:
        return self.temperature0_k


class RampTrajectory(TemperatureTrajectory):
    """T(t) = T_0 + r (t - t_0), r = ``rate_k_per_s`` [K/s]."""

    kind = 'ramp'

    def __init__(self, temperature_k: float, rate_k_per_s: float, start_s: float = 0.0) -> None:
        self.temperature0_k = _real('temperature_k', temperature_k, positive=True)
        self.rate_k_per_s = _real('rate_k_per_s', rate_k_per_s)
        self.start_s = _real('start_s', start_s)

    def _value(self, t: float) -> float:
        return self.temperature0_k + self.rate_k_per_s * (t - self.start_s)


class StepTrajectory(TemperatureTrajectory):
    """T(t) = T_0 for t < t_s, T_1 for t >= t_s."""

    kind = 'step'

    def __init__(self, temperature_k: float, step_at_s: float, step_to_k: float) -> None:
        self.temperature0_k = _real('temperature_k', temperature_k, positive=True)
        self.step_at_s = _real('step_at_s', step_at_s)
        self.step_to_k = _real('step_to_k', step_to_k, positive=True)

    def _value(self, t: float) -> float:
        return self.step_to_k if t >= self.step_at_s else self.temperature0_k


class SinusoidTrajectory(TemperatureTrajectory):
    """T(t) = T_0 + A sin(2 pi t / P + phi), with A < T_0."""

    kind = 'sinusoid'

    def __init__(self, temperature_k: float, amplitude_k: float, period_s: float,
                 phase_rad: float = 0.0) -> None:
        self.temperature0_k = _real('temperature_k', temperature_k, positive=True)
        self.amplitude_k = _real('amplitude_k', amplitude_k, nonnegative=True)
        if self.amplitude_k >= self.temperature0_k:
            raise SimulationError('amplitude_k', f'expected < temperature_k '
                                  f'({self.temperature0_k!r} K), got {self.amplitude_k!r}')
        self.period_s = _real('period_s', period_s, positive=True)
        self.phase_rad = _real('phase_rad', phase_rad)

    def _value(self, t: float) -> float:
        return self.temperature0_k + self.amplitude_k * math.sin(
            2.0 * math.pi * t / self.period_s + self.phase_rad)


class RandomWalkTrajectory(TemperatureTrajectory):
    """
    T(t) = T_0 + W(t - t_0), W a Brownian motion with Var W(t) = 2 D t, D [K^2/s].

    Evaluated at non-decreasing lab times from ``start_s`` on; each increment over dt is
    Normal(0, 2 D dt) from ``rng``.
    """

    kind = 'random_walk'

    def __init__(self, temperature_k: float, diffusion_k2_per_s: float,
                 rng: np.random.Generator, start_s: float = 0.0) -> None:
        self.temperature0_k = _real('temperature_k', temperature_k, positive=True)
        self.diffusion_k2_per_s = _real('diffusion_k2_per_s', diffusion_k2_per_s,
                                        nonnegative=True)
        if not isinstance(rng, np.random.Generator):
            raise SimulationError('rng', f'expected a numpy.random.Generator, got '
                                  f'{type(rng).__name__}')
        self._rng = rng
        self._t = _real('start_s', start_s)
        self._value_k = self.temperature0_k

    def _value(self, t: float) -> float:
        if t < self._t:
            raise SimulationError('lab_time_s', f'a random walk is evaluated at non-decreasing '
                                  f'times; got {t!r} s after {self._t!r} s')
        if t > self._t:
            sigma = math.sqrt(2.0 * self.diffusion_k2_per_s * (t - self._t))
            self._value_k += sigma * float(self._rng.standard_normal())
            self._t = t
        return self._value_k


class ExternalTrajectory(TemperatureTrajectory):
    """
    T(t) set from outside: the last value set at a lab time <= t (piecewise constant).

    Start at ``temperature_k``; :meth:`set_temperature` adds a change at a lab time.
    """

    kind = 'external'

    def __init__(self, temperature_k: float) -> None:
        self.temperature0_k = _real('temperature_k', temperature_k, positive=True)
        self._times = [-math.inf]
        self._values = [self.temperature0_k]

    def set_temperature(self, temperature_k: float, at_lab_time_s: float) -> None:
        """Set T = ``temperature_k`` [K] from lab time ``at_lab_time_s`` [s] on."""
        value = _real('temperature_k', temperature_k, positive=True)
        t = _real('at_lab_time_s', at_lab_time_s)
        i = bisect.bisect_right(self._times, t)
        # A later change overrides every change scheduled after it.
        del self._times[i:], self._values[i:]
        self._times.append(t)
        self._values.append(value)

    def _value(self, t: float) -> float:
        i = max(bisect.bisect_right(self._times, t) - 1, 0)
        if i > 0:                       # changes before the latest one in force are done
            del self._times[:i], self._values[:i]
            i = 0
        return self._values[i]


def _waypoint_value(i: int, name: str, value) -> float:
    # One coordinate of waypoint i, as a SimulationError of field 'waypoints' naming it.
    try:
        return _real(name, value, positive=(name == 'temperature_k'))
    except SimulationError as exc:
        raise SimulationError('waypoints', f'waypoint {i} {name}: {exc.reason}') from None


class PiecewiseTrajectory(TemperatureTrajectory):
    r"""
    T(t) through waypoints (t_i, T_i): linear between them, constant outside.

    For t_i <= t < t_{i+1}, T(t) = T_i + (T_{i+1} - T_i) (t - t_i) / (t_{i+1} - t_i); T(t) =
    T_0 for t < t_0 and the last T for t >= the last time. The times must be non-decreasing;
    a time given twice (t_i = t_{i+1}) is a step: T jumps from T_i to T_{i+1} at t_i, the
    later waypoint in force from that time on (as :class:`StepTrajectory`). A time given three
    times or more is an error (the middle value would never hold).

    ``waypoints`` is a sequence of (t_i [s], T_i [K]) pairs, at least one;
    :meth:`from_flat` builds one from the flat list t_0, T_0, t_1, T_1, ... of a ROS
    parameter.
    """

    kind = 'piecewise'

    def __init__(self, waypoints: Sequence[Tuple[float, float]]) -> None:
        if isinstance(waypoints, (str, bytes)) or not hasattr(waypoints, '__len__'):
            raise SimulationError('waypoints', f'expected a sequence of (t_s, temperature_k) '
                                  f'pairs, got {waypoints!r}')
        if len(waypoints) == 0:
            raise SimulationError('waypoints', 'expected at least one (t_s, temperature_k) '
                                  'pair, got none')
        times, values = [], []
        for i, point in enumerate(waypoints):
            if isinstance(point, (str, bytes)) or not hasattr(point, '__len__') or \
                    len(point) != 2:
                raise SimulationError('waypoints', f'waypoint {i}: expected a pair (t_s, '
                                      f'temperature_k), got {point!r}')
            t = _waypoint_value(i, 't_s', point[0])
            value = _waypoint_value(i, 'temperature_k', point[1])
            if times and t < times[-1]:
                raise SimulationError('waypoints', f'waypoint {i}: times must be '
                                      f'non-decreasing, got {t!r} s after {times[-1]!r} s')
            if len(times) >= 2 and t == times[-1] == times[-2]:
                raise SimulationError('waypoints', f'waypoint {i}: the time {t!r} s is given '
                                      'three times (a step takes two waypoints)')
            times.append(t)
            values.append(value)
        self.times_s = tuple(times)
        self.temperatures_k = tuple(values)
        self.temperature0_k = values[0]

    @classmethod
    def from_flat(cls, flat: Sequence[float]) -> 'PiecewiseTrajectory':
        """Build from the flat list t_0, T_0, t_1, T_1, ... (an even, non-zero length)."""
        if isinstance(flat, (str, bytes)) or not hasattr(flat, '__len__'):
            raise SimulationError('waypoints', f'expected a flat list t0, T0, t1, T1, ..., '
                                  f'got {flat!r}')
        flat = list(flat)
        if not flat or len(flat) % 2:
            raise SimulationError('waypoints', f'expected an even, non-zero number of values '
                                  f'(t0, T0, t1, T1, ...), got {len(flat)}')
        return cls(list(zip(flat[0::2], flat[1::2])))

    def _value(self, t: float) -> float:
        times = self.times_s
        # The last waypoint at a time <= t (the later of a repeated time): a step is in force.
        i = bisect.bisect_right(times, t) - 1
        if i < 0:
            return self.temperatures_k[0]
        if i == len(times) - 1:
            return self.temperatures_k[-1]
        t0, t1 = times[i], times[i + 1]
        v0, v1 = self.temperatures_k[i], self.temperatures_k[i + 1]
        return v0 + (v1 - v0) * (t - t0) / (t1 - t0)


#: Trajectory kinds by name.
TRAJECTORIES: Dict[str, Type[TemperatureTrajectory]] = {
    cls.kind: cls for cls in (ConstantTrajectory, RampTrajectory, StepTrajectory,
                              SinusoidTrajectory, RandomWalkTrajectory, ExternalTrajectory,
                              PiecewiseTrajectory)}


def make_trajectory(kind: str, **parameters) -> TemperatureTrajectory:
    """
    Build the trajectory ``kind`` (a key of :data:`TRAJECTORIES`) from its parameters.

    Raises :class:`~nv_core.errors.SimulationError` (field ``'kind'``) for an unknown kind
    and :class:`~nv_core.errors.UnknownOptionError` for a parameter the kind does not take.
    """
    if kind not in TRAJECTORIES:
        raise SimulationError('kind', f'expected one of {sorted(TRAJECTORIES)}, got {kind!r}')
    try:
        return TRAJECTORIES[kind](**parameters)
    except TypeError as exc:
        raise UnknownOptionError(f'trajectory {kind!r}: {exc}') from exc
