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
The paper's physics checks, as functions that return numbers.

* Depth-two closed form (Results "Analytic mechanism at depth two", appendix
  "Depth-two closed form", Eq. d2-closed): :func:`d2_closed_form_slope`,
  :func:`d2_closed_form_chi`.
* Refocusing sequences (Results "Mechanism of the long-time response"): the readout phase of
  the final block optimised in closed form, :func:`optimize_readout_phase`,
  :func:`ramsey_chi`, :func:`spin_echo_chi`, :func:`cpmg_chi`.
* Effective coherent sensing time and the blocks held near the pole (the t_eff table):
  :func:`effective_sensing_time_s`, :func:`pole_blocks`.
* Robustness with the control phases held at their nominal optimum (Table robustness):
  :func:`retention_t2star`, :func:`retention_amplitude`, :func:`detuning_retention`,
  :func:`acceptance_bandwidth_hz`, :func:`robustness_row`.
* Free-evolution dephasing scale (Results "Relation to precision bounds",
  Eq. free-evolution-F): :func:`free_evolution_bound`, :func:`dephasing_rate_scale`.

Unless a temperature is given, a program is evaluated at its ``operating_temperature_k``
with its own drive frequency ``mw_frequency_hz``.
"""

from dataclasses import dataclass
import math
from typing import Dict, Optional, Tuple

import numpy as np
from nv_core.decoherence import t1_s, t2_s
from nv_core.errors import AnalysisError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.programs import cpmg, PulseProgram, ramsey, resonant_frequency_hz, spin_echo
from nv_core.response import bloch_trajectory, euler_matrix, propagate, response
from nv_core.transduction import kappa_rad_s_per_k
import scipy.optimize


def _temperature(program: PulseProgram, temperature_k: Optional[float]) -> float:
    return program.operating_temperature_k if temperature_k is None else float(temperature_k)


def chi_of(program: PulseProgram, params: NVParameters = DEFAULT_PARAMETERS, *,
           temperature_k: Optional[float] = None) -> float:
    """Return chi_T = |dz/dT| [1/K] of ``program`` at its operating temperature."""
    res = response(program, _temperature(program, temperature_k), params)
    return float(abs(res.dz_dt_per_k))


# ------------------------------------------------------------------ depth two
def d2_closed_form_slope(lam, mu) -> np.ndarray:
    r"""
    Return the optimal depth-two phase slope |d z / d theta|_max (Eq. d2-closed).

    .. math:: |\partial_\theta z|_{\max} = \lambda\mu^2 / \sqrt{\mu^2 - \lambda^2}
              \ (\lambda \le \mu/\sqrt 2), \qquad 2\lambda^2\ (\lambda > \mu/\sqrt 2),

    with per-block transverse and longitudinal decay factors lambda = exp(-tau/T2),
    mu = exp(-tau/T1) (0 < lambda < mu <= 1). The two branches meet at mu^2.
    """
    lam = np.asarray(lam, dtype=float)
    mu = np.asarray(mu, dtype=float)
    if np.any(lam <= 0.0) or np.any(lam >= mu) or np.any(mu > 1.0):
        raise AnalysisError(f'd2 closed form: expected 0 < lambda < mu <= 1, got '
                            f'lambda={lam!r}, mu={mu!r}')
    first = lam <= mu / math.sqrt(2.0)
    with np.errstate(invalid='ignore'):
        branch1 = lam * mu ** 2 / np.sqrt(mu ** 2 - lam ** 2)
    return np.where(first, branch1, 2.0 * lam ** 2)


def d2_closed_form_chi(interrogation_time_s, params: NVParameters = DEFAULT_PARAMETERS, *,
                       temperature_k: Optional[float] = None) -> np.ndarray:
    """
    Return the depth-two closed-form optimum chi_T = kappa tau |d z / d theta|_max [1/K].

    Each of the two blocks lasts tau = t / 2 and accumulates theta = omega tau, so
    d theta / dT = kappa tau. With ``temperature_k=None`` this is the paper's evaluation:
    lambda = exp(-tau/T2*), mu = exp(-tau/T1(T_target)), kappa(T_target). With a temperature
    T it uses the model's T2(T), T1(T) and kappa(T) (at T_target, T2 = T2*/1.00045, which
    removes the 0.05 % gap to the numerical optimum).
    """
    t = np.asarray(interrogation_time_s, dtype=float)
    if np.any(t <= 0.0):
        raise AnalysisError(f'interrogation_time_s: expected > 0, got {interrogation_time_s!r}')
    tau = 0.5 * t
    temp = params.t_target_k if temperature_k is None else float(temperature_k)
    t2 = params.t2_star_s if temperature_k is None else float(t2_s(temp, params))
    t1 = float(t1_s(temp, params))
    slope = d2_closed_form_slope(np.exp(-tau / t2), np.exp(-tau / t1))
    return float(kappa_rad_s_per_k(temp, params)) * tau * slope


# --------------------------------------------------------------- readout phase
@dataclass(frozen=True)
class PhaseOptimum:
    """A program with its final-block readout phase optimised, and its response."""

    program: PulseProgram
    phase_rad: float
    z: float
    dz_dt_per_k: float

    @property
    def chi_per_k(self) -> float:
        """chi_T = |dz/dT| [1/K]."""
        return abs(self.dz_dt_per_k)


def _with_phase(program: PulseProgram, phase_rad: float) -> PulseProgram:
    euler = [list(row) for row in program.euler_rad]
    euler[-1][2] = float(phase_rad)
    return program.replace(euler_rad=euler)


#: Relative size below which the phase-independent part c of dz/dT is rounding noise.
_PHASE_ROUNDING = 1e-9


def optimize_readout_phase(program: PulseProgram, params: NVParameters = DEFAULT_PARAMETERS,
                           *, temperature_k: Optional[float] = None,
                           frozen_rates_k: Optional[float] = None) -> PhaseOptimum:
    """
    Optimise the readout phase phi = gamma_d of the final block in closed form.

    With U_d = Rz(alpha) Rx(beta) Rz(phi), the measured z is
    cos(beta) z' + sin(beta) (x' sin phi + y' cos phi) for the state (x', y', z') before U_d,
    so dz/dT(phi) = a sin(phi) + b cos(phi) + c. Three evaluations (phi = 0, pi/2, pi) give
    a, b, c, and max |dz/dT| = hypot(a, b) + |c| at phi = atan2(s a, s b), s = sign(c)
    (s = 1 when c = 0). For Ramsey, echo and CPMG (beta = pi/2) c = 0 and this is
    :func:`nv_core.control.optimize_ramsey`'s rule (same phase, same sign of z).
    """
    temp = _temperature(program, temperature_k)

    def evaluate(phi: float):
        res = response(_with_phase(program, phi), temp, params, frozen_rates_k=frozen_rates_k)
        return float(res.z), float(res.dz_dt_per_k)

    (z0, f0), (z1, f1), (z2, f2) = evaluate(0.0), evaluate(0.5 * math.pi), evaluate(math.pi)
    c = 0.5 * (f0 + f2)
    b = 0.5 * (f0 - f2)
    if abs(c) <= _PHASE_ROUNDING * math.hypot(f1, b):
        c = 0.0                                 # beta_d = pi/2: c vanishes up to rounding
    a = f1 - c
    sign = -1.0 if c < 0.0 else 1.0
    phi = math.atan2(sign * a, sign * b)
    zc = 0.5 * (z0 + z2)
    zb = 0.5 * (z0 - z2)
    za = z1 - zc
    return PhaseOptimum(program=_with_phase(program, phi), phase_rad=phi,
                        z=za * math.sin(phi) + zb * math.cos(phi) + zc,
                        dz_dt_per_k=a * math.sin(phi) + b * math.cos(phi) + c)


def _resonant(params: NVParameters, temperature_k: Optional[float]) -> Dict[str, float]:
    temp = params.t_target_k if temperature_k is None else float(temperature_k)
    return {'operating_temperature_k': temp,
            'mw_frequency_hz': resonant_frequency_hz(temp, params)}


def ramsey_chi(interrogation_time_s: float, params: NVParameters = DEFAULT_PARAMETERS, *,
               temperature_k: Optional[float] = None,
               frozen_rates_k: Optional[float] = None) -> float:
    """Return chi_T [1/K] of phase-optimised Ramsey of free time t, resonant at T."""
    prog = ramsey(interrogation_time_s, 0.0, **_resonant(params, temperature_k))
    return optimize_readout_phase(prog, params, frozen_rates_k=frozen_rates_k).chi_per_k


def spin_echo_chi(total_time_s: float, params: NVParameters = DEFAULT_PARAMETERS, *,
                  temperature_k: Optional[float] = None,
                  frozen_rates_k: Optional[float] = None) -> float:
    """
    Return chi_T [1/K] of a phase-optimised Hahn echo pi/2 - t/2 - pi_y - t/2 - pi/2(phi).

    The pi pulse reverses the static thermometric phase, so only the temperature dependence
    of the decoherence rates remains (exactly zero with ``frozen_rates_k``).
    """
    prog = spin_echo(total_time_s, 0.0, **_resonant(params, temperature_k))
    return optimize_readout_phase(prog, params, frozen_rates_k=frozen_rates_k).chi_per_k


def cpmg_chi(n_pi: int, total_time_s: float, params: NVParameters = DEFAULT_PARAMETERS, *,
             temperature_k: Optional[float] = None,
             frozen_rates_k: Optional[float] = None) -> float:
    """Return chi_T [1/K] of phase-optimised CPMG-n (n pi_y pulses) of total free time t."""
    prog = cpmg(n_pi, total_time_s, 0.0, **_resonant(params, temperature_k))
    return optimize_readout_phase(prog, params, frozen_rates_k=frozen_rates_k).chi_per_k


# ---------------------------------------------------------- effective sensing time
#: Optimal dimensionless step k h of a central second difference: truncation (k h)^2 / 12
#: and rounding 4 eps / (k h)^2 (relative to |z'''| = k^2 |z'|) balance at (48 eps)^(1/4).
_KH_OPTIMAL = (48.0 * np.finfo(float).eps) ** 0.25


def effective_sensing_time_s(program: PulseProgram, params: NVParameters = DEFAULT_PARAMETERS,
                             *, temperature_k: Optional[float] = None,
                             step_k: Optional[float] = None) -> float:
    r"""
    Return the effective coherent sensing time t_eff [s] of ``program`` at its operating point.

    Near the operating point z(T) ~ A sin[k (T - T0)] with k = kappa t_eff, so

    .. math:: k = \sqrt{|z'''(T_0)| / |z'(T_0)|}, \qquad t_\mathrm{eff} = k / \kappa(T_0).

    z' is the analytic dz/dT of :func:`nv_core.response.response`; z''' is its central
    second difference (z'(T0 + h) - 2 z'(T0) + z'(T0 - h)) / h^2. For a sinusoid its
    relative truncation error is (k h)^2 / 12 and its rounding error about
    4 eps / (k h)^2; both are ~1e-7 at k h = (48 eps)^(1/4) ~ 1e-3. The step is
    h = 1e-3 / k, with k first estimated from the nominal time (k <= kappa t) and then
    once more from the measured k. ``step_k`` overrides h [K].
    """
    temp = _temperature(program, temperature_k)
    kappa = float(kappa_rad_s_per_k(temp, params))

    def curvature(h: float) -> Tuple[float, float]:
        d = response(program, np.array([temp - h, temp, temp + h]), params).dz_dt_per_k
        return float(d[1]), float((d[2] - 2.0 * d[1] + d[0]) / h ** 2)

    if step_k is not None:
        if not step_k > 0.0:
            raise AnalysisError(f'step_k: expected > 0, got {step_k!r}')
        d1, d3 = curvature(float(step_k))
    else:
        k = kappa * program.interrogation_time_s
        for _ in range(2):
            d1, d3 = curvature(_KH_OPTIMAL / k)
            if d1 == 0.0 or d3 == 0.0:
                break
            k = math.sqrt(abs(d3) / abs(d1))
    if d1 == 0.0:
        raise AnalysisError('effective sensing time: dz/dT vanishes at the operating point')
    return math.sqrt(abs(d3) / abs(d1)) / kappa


def pole_blocks(program: PulseProgram, params: NVParameters = DEFAULT_PARAMETERS, *,
                temperature_k: Optional[float] = None,
                at: str = 'rotation') -> Tuple[int, int]:
    """
    Count the d + 1 states of the sequence that are held near the pole, |z| > hypot(x, y).

    ``at='rotation'`` (default) takes the states after each rotation U_k, k = 0..d, from
    :func:`nv_core.response.bloch_trajectory`. ``at='free_evolution'`` takes the states the
    paper's Fig. bloch shows: the prepared |0> and the state at the end of each of the d
    free-evolution blocks (before U_k, k = 1..d). Returns (n_near_pole, d + 1).
    """
    if at not in ('rotation', 'free_evolution'):
        raise AnalysisError(f"at: expected 'rotation' or 'free_evolution', got {at!r}")
    traj = bloch_trajectory(program, _temperature(program, temperature_k), params)[:, :, 0]
    if at == 'free_evolution':
        before = [euler_matrix(*program.angles[k]).T @ traj[k]
                  for k in range(1, program.depth + 1)]
        traj = np.array([np.array([0.0, 0.0, 1.0])] + before)
    x, y, z = traj[:, 0], traj[:, 1], traj[:, 2]
    return int(np.count_nonzero(np.abs(z) > np.hypot(x, y))), int(traj.shape[0])


# ------------------------------------------------------------------ robustness
def _retention(chi: float, chi0: float) -> float:
    if chi0 == 0.0:
        raise AnalysisError('retention: the nominal program has chi_T = 0')
    return chi / chi0


def retention_t2star(program: PulseProgram, fraction: float,
                     params: NVParameters = DEFAULT_PARAMETERS) -> float:
    """
    Return chi_T(T2* (1 + fraction)) / chi_T(T2*) with the program's angles fixed.

    The sensor's T2* is miscalibrated by ``fraction`` (T2_min is lowered with it if the
    new T2* would fall below the floor, since T2_min <= T2* is required).
    """
    if not fraction > -1.0:
        raise AnalysisError(f'fraction: expected > -1, got {fraction!r}')
    t2 = params.t2_star_s * (1.0 + float(fraction))
    changed = params.replace(t2_star_s=t2, t2_min_s=min(params.t2_min_s, t2))
    return _retention(chi_of(program, changed), chi_of(program, params))


def scale_amplitude(program: PulseProgram, fraction: float) -> PulseProgram:
    """Return ``program`` with every x-rotation angle beta_k scaled by (1 + fraction)."""
    euler = np.array(program.euler_rad)
    euler[:, 1] *= 1.0 + float(fraction)
    return program.replace(euler_rad=euler.tolist())


def retention_amplitude(program: PulseProgram, fraction: float,
                        params: NVParameters = DEFAULT_PARAMETERS) -> float:
    """Return chi_T with every beta_k scaled by (1 + fraction) over the nominal chi_T."""
    return _retention(chi_of(scale_amplitude(program, fraction), params),
                      chi_of(program, params))


def detuned_response(program: PulseProgram, detunings_hz,
                     params: NVParameters = DEFAULT_PARAMETERS, *,
                     temperature_k: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return z and dz/dT [1/K] with the drive at mw_frequency_hz + delta, vectorised over delta.

    The free-evolution phase becomes theta = (omega_q(T) - 2 pi (f_mw + delta)) tau; the
    decoherence (lambda, mu, z_eq and their T-derivatives) is that of T. This is the
    propagation engine :func:`nv_core.response.propagate` with the temperature fixed and the
    detuning as the vectorised axis (it equals ``response(program.replace(mw_frequency_hz=
    f + delta), T)`` for every delta).
    """
    res = propagate(program.angles, program.tau_s, _temperature(program, temperature_k),
                    detunings_hz, mw_frequency_hz=program.mw_frequency_hz, params=params)
    return res.z, res.dz_dt_per_k


def detuning_retention(program: PulseProgram, detunings_hz,
                       params: NVParameters = DEFAULT_PARAMETERS) -> np.ndarray:
    """
    Return |dz/dT(delta)| / |dz/dT(0)| for drive detunings delta [Hz], angles fixed.

    Vectorised over ``detunings_hz`` (see :func:`detuned_response`).
    """
    _, d0 = detuned_response(program, 0.0, params)
    _, d = detuned_response(program, detunings_hz, params)
    return _retention(np.abs(d), abs(float(d0)))


def acceptance_bandwidth_hz(program: PulseProgram, params: NVParameters = DEFAULT_PARAMETERS,
                            *, threshold: float = 0.5, points_per_period: int = 64) -> float:
    """
    Return the detuning acceptance bandwidth [Hz]: full width of the retention > threshold.

    The contiguous interval around delta = 0 over which :func:`detuning_retention` exceeds
    ``threshold`` is found on each side from a continuous scan (step 1 / (64 t): the response
    is a trigonometric polynomial in 2 pi delta tau of degree d, whose fastest period in delta
    is 1 / (d tau) = 1 / t), and each edge is refined by Brent's method. Revivals of the
    accumulated phase (period 1 / tau in delta) lie outside the scanned interval |delta| < 1/tau.
    """
    if not 0.0 < threshold < 1.0:
        raise AnalysisError(f'threshold: expected 0 < threshold < 1, got {threshold!r}')
    step = 1.0 / (int(points_per_period) * program.interrogation_time_s)
    n = int(math.ceil(1.0 / (program.tau_s * step)))

    def excess(d: float) -> float:
        return float(detuning_retention(program, d, params)) - threshold

    edges = []
    for sign in (-1.0, 1.0):
        grid = sign * step * np.arange(1, n + 1)
        below = np.flatnonzero(detuning_retention(program, grid, params) <= threshold)
        if below.size == 0:
            raise AnalysisError(f'acceptance bandwidth: the retention stays above {threshold} '
                                f'for |delta| < {n * step:.6g} Hz')
        i = int(below[0])
        inner = 0.0 if i == 0 else float(grid[i - 1])
        outer = float(grid[i])
        if excess(outer) == 0.0:
            edges.append(outer)
        else:
            edges.append(scipy.optimize.brentq(excess, inner, outer, xtol=1e-9 * step))
    return float(edges[1] - edges[0])


def robustness_row(program: PulseProgram,
                   params: NVParameters = DEFAULT_PARAMETERS) -> Dict[str, float]:
    """
    Return one row of the paper's Table robustness for ``program`` (angles fixed).

    Keys: ``t2star_minus_10`` and ``t2star_plus_10`` (retention at T2* -+ 10 %),
    ``amplitude_1pct`` and ``amplitude_5pct`` (worse of the retentions at beta (1 +- 0.01)
    and beta (1 +- 0.05)), ``bandwidth_mhz`` (:func:`acceptance_bandwidth_hz` in MHz).
    """
    return {
        't2star_minus_10': retention_t2star(program, -0.10, params),
        't2star_plus_10': retention_t2star(program, 0.10, params),
        'amplitude_1pct': min(retention_amplitude(program, f, params) for f in (-0.01, 0.01)),
        'amplitude_5pct': min(retention_amplitude(program, f, params) for f in (-0.05, 0.05)),
        'bandwidth_mhz': acceptance_bandwidth_hz(program, params) / 1e6,
    }


# ------------------------------------------------------------- precision bounds
def _gamma_kappa(params: NVParameters, temperature_k: Optional[float]) -> Tuple[float, float]:
    temp = params.t_target_k if temperature_k is None else float(temperature_k)
    t2 = params.t2_star_s if temperature_k is None else float(t2_s(temp, params))
    return 1.0 / t2, float(kappa_rad_s_per_k(temp, params))


def free_evolution_bound(interrogation_time_s, params: NVParameters = DEFAULT_PARAMETERS, *,
                         temperature_k: Optional[float] = None) -> np.ndarray:
    """
    Return the free-evolution Fisher information F(t) = kappa^2 t^2 exp(-2 gamma t) [1/K^2].

    Eq. free-evolution-F, gamma = 1/T2 the transverse decay rate. With ``temperature_k=None``
    (the paper's evaluation) gamma = 1/T2* and kappa = kappa(T_target); with a temperature T,
    gamma = 1/T2(T) and kappa = kappa(T).
    """
    gamma, kappa = _gamma_kappa(params, temperature_k)
    t = np.asarray(interrogation_time_s, dtype=float)
    return kappa ** 2 * t ** 2 * np.exp(-2.0 * gamma * t)


def dephasing_rate_scale(params: NVParameters = DEFAULT_PARAMETERS, *,
                         temperature_k: Optional[float] = None) -> float:
    """
    Return the dephasing-limited information rate kappa^2 / (2 gamma) [1/(K^2 s)].

    Phase diffusion of variance 2 gamma t gives F = kappa^2 t / (2 gamma). The free-evolution
    F(t) / t = kappa^2 t exp(-2 gamma t) peaks at t = 1 / (2 gamma) = T2 / 2 at 1/e of it.
    gamma and kappa as in :func:`free_evolution_bound`.
    """
    gamma, kappa = _gamma_kappa(params, temperature_k)
    return kappa ** 2 / (2.0 * gamma)
