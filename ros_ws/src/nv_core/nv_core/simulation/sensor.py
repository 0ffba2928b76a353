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
The simulated sensor: the paper's NV thermometer at a true temperature, behind :class:`Backend`.

Per batch of N shots of the armed program, starting at lab time t_s:

1. the batch covers [t_s, t_s + N t_cyc] (Eq. tcyc-dose); it is split into ``substeps`` = M
   equal sub-intervals (default 1), sub-interval j gets N_j shots (N split as evenly as
   possible, the first N mod M get one more) and the true temperature T_j = T(t_j) at its
   midpoint t_j from the trajectory;
2. z_j = z(T_j) from the one propagation engine :func:`nv_core.response.propagate` under the
   TRUE sensor parameters (``params``, with ``Imperfections.t2_star_s`` if set), the drive
   detuned by ``Imperfections.detuning_hz`` and every beta_k scaled by (1 + amplitude_error)
   (:func:`nv_core.analysis.scale_amplitude`);
3. the histogram of the N_j shots from the exact readout model
   (:func:`nv_core.photons.sample_histogram`: Binomial(N_j, p0) bright shots, then Poisson
   counts, drawn directly at a cost independent of N_j), with the photon means
   n0' = eta(t_j) n0 + b and n1' = eta(t_j) n1 + b: collection efficiency eta (drifting in lab
   time) times the spin-dependent means, plus a background (dark) count of mean b per shot.
   Poisson(eta n + b) is the sum of independent Poisson(eta n) and Poisson(b) counts, so the
   sampling stays exact.

The histograms of the sub-intervals are added. With M = 1 the batch is evaluated at its
midpoint: for a trajectory that moves appreciably within a batch (a ramp of r K/s over N t_cyc)
this replaces the mean of z over the batch by z at the mean time, a second-order error
(z'' (r N t_cyc)^2 / 24); raise ``substeps`` (or use smaller batches) to resolve it.
:attr:`Batch.true_temperature_k` is T at the batch midpoint (M = 1; the shot-weighted mean
of the T_j for M > 1), :attr:`Batch.true_z` the shot-weighted mean of the z_j.

Efficiency drift eta(t) (off by default): ``'linear'``, eta = 1 + r t with r =
``efficiency_rate_per_s`` [1/s] (must stay > 0); ``'random_walk'``, log eta a Brownian
motion with Var(log eta(t)) = 2 D_eta t, D_eta = ``efficiency_diffusion_per_s`` [1/s], drawn
from the sensor's generator.
"""

from dataclasses import dataclass
import math
import numbers
import time
from typing import Any, Callable, Optional, Tuple

import numpy as np
from nv_core.analysis import scale_amplitude
from nv_core.checks import real_number
from nv_core.errors import NotArmedError, SimulationError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.photons import sample_histogram
from nv_core.programs import PulseProgram
from nv_core.response import propagate
from nv_core.simulation.backend import (apply_limits, ArmReport, Backend, BackendLimits, Batch,
                                        batch_shots, ProgramRateLimiter)
from nv_core.simulation.trajectories import TemperatureTrajectory

#: Kinds of :attr:`Imperfections.efficiency_drift`.
EFFICIENCY_DRIFTS = ('none', 'linear', 'random_walk')


def _number(name: str, value, *, nonnegative: bool = False) -> float:
    return real_number(name, value, SimulationError, nonnegative=nonnegative)


@dataclass(frozen=True)
class Imperfections:
    """
    The lab's imperfections of the simulated sensor; all off by default (frozen, validated).

    Attributes
    ----------
    background_photons
        Mean background (dark) counts b per shot, added to both n0 and n1 (>= 0).
    efficiency_drift
        ``'none'``, ``'linear'`` or ``'random_walk'`` (see the module docstring).
    efficiency_rate_per_s
        r of the linear drift eta = 1 + r t [1/s].
    efficiency_diffusion_per_s
        D_eta of the random-walk drift, Var(log eta) = 2 D_eta t [1/s].
    detuning_hz
        Static detuning delta [Hz] of the drive: theta = (omega_q - 2 pi (f_mw + delta)) tau.
    amplitude_error
        Fractional error epsilon on every pulse angle beta_k -> (1 + epsilon) beta_k (> -1).
    t2_star_s
        True T2* [s] of the sample if it differs from ``params`` (``None``: as ``params``);
        the T2 floor is lowered with it if needed, as in
        :func:`nv_core.analysis.retention_t2star`.

    """

    background_photons: float = 0.0
    efficiency_drift: str = 'none'
    efficiency_rate_per_s: float = 0.0
    efficiency_diffusion_per_s: float = 0.0
    detuning_hz: float = 0.0
    amplitude_error: float = 0.0
    t2_star_s: Optional[float] = None

    def __post_init__(self) -> None:
        for name in ('background_photons', 'efficiency_diffusion_per_s'):
            object.__setattr__(self, name, _number(name, getattr(self, name), nonnegative=True))
        for name in ('efficiency_rate_per_s', 'detuning_hz', 'amplitude_error'):
            object.__setattr__(self, name, _number(name, getattr(self, name)))
        if self.efficiency_drift not in EFFICIENCY_DRIFTS:
            raise SimulationError('efficiency_drift', f'expected one of '
                                  f'{list(EFFICIENCY_DRIFTS)}, got {self.efficiency_drift!r}')
        if not self.amplitude_error > -1.0:
            raise SimulationError('amplitude_error', f'expected > -1, got '
                                  f'{self.amplitude_error!r}')
        if self.t2_star_s is not None:
            t2 = _number('t2_star_s', self.t2_star_s)
            if not t2 > 0.0:
                raise SimulationError('t2_star_s', f'expected > 0 s, got {t2!r}')
            object.__setattr__(self, 't2_star_s', t2)

    def true_parameters(self, params: NVParameters) -> NVParameters:
        """Return ``params`` with the true T2* applied (unchanged if ``t2_star_s`` is None)."""
        if self.t2_star_s is None:
            return params
        return params.replace(t2_star_s=self.t2_star_s,
                              t2_min_s=min(params.t2_min_s, self.t2_star_s))


class SimulatedSensor(Backend):
    """
    The simulated NV sensor: exact Lindblad response, exact readout, lab clock, interlock.

    Parameters
    ----------
    trajectory
        True temperature T(t) of the sample against lab time.
    rng
        The generator of every random number of the sensor (required; no hidden seed).
    params
        True sensor parameters (default: the paper's); they may differ from the model the
        sequencer and estimator assume.
    limits
        Resource limits and interlock ceilings (default :class:`BackendLimits`).
    imperfections
        Background, efficiency drift, detuning, amplitude error, true T2* (default: none).
    substeps
        Sub-intervals per batch at which the trajectory is evaluated (default 1: midpoint).
    lab_time_s
        Lab time at the start [s] (default 0).
    clock
        Wall clock for the rate of programs [s] (default :func:`time.monotonic`).

    """

    def __init__(self, trajectory: TemperatureTrajectory, rng: np.random.Generator, *,
                 params: NVParameters = DEFAULT_PARAMETERS,
                 limits: Optional[BackendLimits] = None,
                 imperfections: Optional[Imperfections] = None, substeps: int = 1,
                 lab_time_s: float = 0.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not isinstance(trajectory, TemperatureTrajectory):
            raise SimulationError('trajectory', f'expected a TemperatureTrajectory, got '
                                  f'{type(trajectory).__name__}')
        if not isinstance(rng, np.random.Generator):
            raise SimulationError('rng', f'expected a numpy.random.Generator, got '
                                  f'{type(rng).__name__}')
        if not isinstance(params, NVParameters):
            raise SimulationError('params', f'expected NVParameters, got '
                                  f'{type(params).__name__}')
        if (isinstance(substeps, bool) or not isinstance(substeps, numbers.Integral)
                or substeps < 1):
            raise SimulationError('substeps', f'expected an integer >= 1, got {substeps!r}')
        self.trajectory = trajectory
        self._rng = rng
        self._limits = limits if limits is not None else BackendLimits()
        self.imperfections = imperfections if imperfections is not None else Imperfections()
        self.params = params
        self.true_params = self.imperfections.true_parameters(params)
        self._substeps = int(substeps)
        self._lab_time_s = _number('lab_time_s', lab_time_s)
        self._rate = ProgramRateLimiter(self._limits.max_programs_per_s, clock)
        self._armed: Optional[ArmReport] = None
        self._angles = None
        # (angles, true parameters, (T, tau, detuning, f_mw), z) of the last true_z.
        self._z_memo: Optional[Tuple[Any, NVParameters, Tuple[float, ...], float]] = None
        self._seq = 0
        self._eta_t = self._lab_time_s
        self._log_eta = 0.0
        self._readout_cache = {}

    # ------------------------------------------------------------------ Backend
    @property
    def limits(self) -> BackendLimits:
        """Resource limits and interlock ceilings."""
        return self._limits

    @property
    def lab_time_s(self) -> float:
        """Lab time [s] where the next batch starts."""
        return self._lab_time_s

    @property
    def armed(self) -> Optional[ArmReport]:
        """Report of the running program (``None`` while idle)."""
        return self._armed

    @property
    def batch_seq(self) -> int:
        """Index the next batch will carry."""
        return self._seq

    def arm(self, program: PulseProgram) -> ArmReport:
        """
        Validate ``program`` (limits, rate, interlock) and run it from the next batch on.

        Raises the :class:`~nv_core.errors.ProgramError` family (``LimitError``,
        ``InterlockError``) with the field and the reason; the running program is then kept.
        """
        report = apply_limits(program, self._limits)
        now = self._rate.check()
        angles = program.angles
        if self.imperfections.amplitude_error != 0.0:
            angles = scale_amplitude(report.program, self.imperfections.amplitude_error).angles
        self._rate.record(now)
        self._armed = report
        self._angles = angles
        return report

    def run(self, shots: Optional[int] = None) -> Batch:
        """
        Execute ``shots`` shots (default: the armed program's ``shots``); see the module doc.

        Raises :class:`~nv_core.errors.NotArmedError` before the first :meth:`arm` and
        :class:`~nv_core.errors.LimitError` (field ``'shots'``) for shots outside
        [1, max_shots_per_batch].
        """
        report = self._armed
        if report is None:
            raise NotArmedError('no program armed: the backend is idle')
        program = report.program
        shots = batch_shots(shots, program, self._limits)
        t_cyc = report.cycle_time_s
        start = self._lab_time_s
        end = start + shots * t_cyc
        m = min(self._substeps, shots)
        base, extra = divmod(shots, m)
        hist = np.zeros(1, dtype=np.int64)
        z_sum = 0.0
        temp_sum = 0.0
        t0 = start
        for j in range(m):
            n_j = base + (1 if j < extra else 0)
            t_mid = t0 + 0.5 * n_j * t_cyc
            temp_j = self.trajectory.temperature_k(t_mid)
            z_j = self.true_z(temp_j)
            h = sample_histogram(z_j, n_j, self._rng, self._readout(t_mid))
            if m == 1:
                hist = h                      # a fresh array from the sampler
            else:
                if h.size > hist.size:
                    h, hist = hist, h
                hist[:h.size] += h
            z_sum += n_j * z_j
            temp_sum += n_j * temp_j
            t0 += n_j * t_cyc
        hist.setflags(write=False)
        batch = Batch(histogram=hist, shots=shots, program_hash=report.content_hash,
                      batch_seq=self._seq, lab_start_s=start, lab_end_s=end,
                      true_temperature_k=temp_sum / shots, true_z=z_sum / shots)
        self._seq += 1
        self._lab_time_s = end
        return batch

    # ---------------------------------------------------------------- the model
    def true_z(self, temperature_k: float) -> float:
        """Return z of the armed program at ``temperature_k`` for the TRUE sample (no noise)."""
        if self._armed is None:
            raise NotArmedError('no program armed: the backend is idle')
        program = self._armed.program
        key = (temperature_k, program.tau_s, self.imperfections.detuning_hz,
               program.mw_frequency_hz)
        memo = self._z_memo
        if memo is not None and memo[0] is self._angles and memo[1] is self.true_params \
                and memo[2] == key:
            return memo[3]           # a constant truth: one propagation per program
        z = float(propagate(self._angles, program.tau_s, temperature_k,
                            self.imperfections.detuning_hz,
                            mw_frequency_hz=program.mw_frequency_hz,
                            params=self.true_params).z)
        self._z_memo = (self._angles, self.true_params, key, z)
        return z

    def efficiency(self, lab_time_s: float) -> float:
        """
        Return the collection efficiency factor eta at ``lab_time_s`` (1 without drift).

        The random-walk drift is evaluated at non-decreasing times (it advances its state).
        """
        imp = self.imperfections
        if imp.efficiency_drift == 'linear':
            eta = 1.0 + imp.efficiency_rate_per_s * lab_time_s
            if not eta > 0.0:
                raise SimulationError('efficiency_rate_per_s', f'the collection efficiency '
                                      f'reached {eta!r} at lab time {lab_time_s!r} s')
            return eta
        if imp.efficiency_drift == 'random_walk':
            dt = lab_time_s - self._eta_t
            if dt > 0.0:
                self._log_eta += math.sqrt(2.0 * imp.efficiency_diffusion_per_s * dt) * float(
                    self._rng.standard_normal())
                self._eta_t = lab_time_s
            return math.exp(self._log_eta)
        return 1.0

    def readout_parameters(self, lab_time_s: float) -> NVParameters:
        """Return the true parameters with n0, n1 of the readout at ``lab_time_s``."""
        return self._readout(lab_time_s)

    def _readout(self, lab_time_s: float) -> NVParameters:
        eta = self.efficiency(lab_time_s)
        b = self.imperfections.background_photons
        if eta == 1.0 and b == 0.0:
            return self.true_params
        key = (eta, b)
        params = self._readout_cache.get(key)
        if params is None:
            params = self.true_params.replace(n0_photons=eta * self.true_params.n0_photons + b,
                                              n1_photons=eta * self.true_params.n1_photons + b)
            if len(self._readout_cache) > 64:
                self._readout_cache.clear()
            self._readout_cache[key] = params
        return params
