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
(a) z(T) of one d = 10 program: nv_core.response against two QuTiP implementations.

Both QuTiP models are written independently from the paper's Lindblad model: basis(2, 0) = |0>
(sigma_z = +1, bright); our sigma_- = |0><1| is qutip.sigmap(), our sigma_+ is
qutip.sigmam(); H = (Delta / 2) sigma_z in the rotating frame of the drive,
Delta = omega_q(T) - 2 pi f_mw; collapse operators sqrt(Gamma_down) sigma_-,
sqrt(Gamma_up) sigma_+, sqrt(Gamma_phi / 2) sigma_z from nv_core.decoherence.rates.

* ``mesolve``: the master equation integrated block by block, pulses
  U_k = Rz(alpha) Rx(beta) Rz(gamma) applied as unitaries between the solves.
* ``superop`` (the fair baseline, the one a QuTiP user would pick): the exact propagator of a
  free block, ``(liouvillian(H, c_ops) * tau).expm()``, computed once per temperature and
  reused for the d blocks; the pulses as unitary superoperators ``to_super(U_k)``, built once
  per program (outside the timing, like our cached pulse matrices).

Every side is timed with the same statistic (:func:`_common.median_time`: a warm-up run, then
the median of 5 runs). QuTiP computes z only; ours z and dz/dT. For N = 1 every timed call
uses a new temperature (the simulated backend's case: a new true temperature per batch), so
no per-temperature cache can help. Aim: >= 10x the fair baseline at a single temperature and
>= 300x mesolve on a scan. Results also go to ``bench/results/bench_qutip.json``.
"""

import math

import _common  # noqa: F401, I100  (single-threaded BLAS, import path)

import numpy as np  # noqa: I100, I202
from nv_core import angle_table
from nv_core.decoherence import rates
from nv_core.parameters import DEFAULT_PARAMETERS, TWO_PI
from nv_core.response import response
from nv_core.transduction import qubit_frequency_rad_s

#: Sizes of the temperature scan.
SCAN_SIZES = (1, 8, 64)
AIM_SINGLE = 10.0
AIM_SCAN = 300.0


def _qutip():
    import qutip
    return qutip


def _master_equation(qutip, program, temperature_k, params):
    r = rates(float(temperature_k), params)
    omega = float(qubit_frequency_rad_s(float(temperature_k), params))
    h = 0.5 * (omega - TWO_PI * program.mw_frequency_hz) * qutip.sigmaz()
    c_ops = [math.sqrt(float(r.gamma_down)) * qutip.sigmap(),     # our sigma_- = |0><1|
             math.sqrt(float(r.gamma_up)) * qutip.sigmam()]       # our sigma_+
    if float(r.gamma_phi) > 0.0:
        c_ops.append(math.sqrt(0.5 * float(r.gamma_phi)) * qutip.sigmaz())
    return h, c_ops


def _pulses(qutip, program):
    def rot(axis, angle):
        return (-0.5j * angle * axis).expm()
    return [rot(qutip.sigmaz(), a) * rot(qutip.sigmax(), b) * rot(qutip.sigmaz(), g)
            for a, b, g in program.angles]


class QutipMesolve:
    """z(T) with ``qutip.mesolve`` block by block, pulses as unitaries between the solves."""

    def __init__(self, program, params=DEFAULT_PARAMETERS):
        self.qutip = _qutip()
        self.program = program
        self.params = params
        self.unitaries = _pulses(self.qutip, program)
        self.options = {'atol': 1e-12, 'rtol': 1e-10, 'nsteps': 100000}

    def __call__(self, temperatures):
        """Return z at each temperature (one mesolve chain per temperature)."""
        qutip = self.qutip
        out = []
        for temp in np.atleast_1d(temperatures):
            h, c_ops = _master_equation(qutip, self.program, temp, self.params)
            rho = qutip.ket2dm(qutip.basis(2, 0))
            rho = self.unitaries[0] * rho * self.unitaries[0].dag()
            for u in self.unitaries[1:]:
                res = qutip.mesolve(h, rho, [0.0, self.program.tau_s], c_ops,
                                    options=self.options)
                rho = u * res.states[-1] * u.dag()
            out.append(qutip.expect(qutip.sigmaz(), rho))
        return np.array(out)


class QutipSuperoperator:
    """
    z(T) with the exact superoperator propagator: the fair QuTiP baseline.

    Per temperature: ``E = (liouvillian(H, c_ops) * tau).expm()`` once, then
    vec(rho) -> S_k E ... S_1 E S_0 vec(rho0) with S_k = ``to_super(U_k)`` (built once, dense).
    """

    def __init__(self, program, params=DEFAULT_PARAMETERS):
        qutip = self.qutip = _qutip()
        self.program = program
        self.params = params
        self.supers = [qutip.to_super(u).to('dense') for u in _pulses(qutip, program)]
        self.rho0 = qutip.operator_to_vector(qutip.ket2dm(qutip.basis(2, 0))).to('dense')

    def propagator(self, temperature_k):
        """Return the free-block superoperator exp(L tau) at one temperature."""
        h, c_ops = _master_equation(self.qutip, self.program, temperature_k, self.params)
        return (self.qutip.liouvillian(h, c_ops) * self.program.tau_s).expm()

    def __call__(self, temperatures):
        """Return z at each temperature."""
        qutip = self.qutip
        out = []
        for temp in np.atleast_1d(temperatures):
            e = self.propagator(temp)
            v = self.supers[0] * self.rho0
            for s in self.supers[1:]:
                v = s * (e * v)
            out.append(qutip.expect(qutip.sigmaz(), qutip.vector_to_operator(v)))
        return np.array(out)


def _single_temperature_time(func):
    # Median time per call, a new temperature at every call (never repeated: the golden-ratio
    # sequence in [304, 306] K), so no per-temperature cache can help.
    state = {'i': 0}

    def call():
        state['i'] += 1
        func(304.0 + 2.0 * ((state['i'] * 0.6180339887498949) % 1.0))
    return _common.median_time(call, number=64)


def main():
    """Run the benchmark, print the ratios and write the JSON."""
    _common.header('(a) d = 10 program: nv_core.response vs QuTiP (mesolve, superoperator)')
    qutip = _qutip()
    program = angle_table.load_default_angle_table().lookup(10, 3.0).program()
    mesolve = QutipMesolve(program)
    superop = QutipSuperoperator(program)
    print(f'qutip {qutip.__version__}; program d = 10, t = 3 T2*; temperatures in [304, 306] K;'
          f' statistic: median of {_common.REPEATS} runs after a warm-up')
    print(f'{"N":>4} {"mesolve [ms]":>13} {"superop [ms]":>13} {"ours z,dz [ms]":>15} '
          f'{"vs mesolve":>11} {"vs superop":>11}')
    rows = []
    for n in SCAN_SIZES:
        if n == 1:
            t_ours = _single_temperature_time(lambda t: response(program, t))
            t_sup = _single_temperature_time(superop)
            t_me = _common.median_time(lambda: mesolve(305.0), number=3)
        else:
            temps = np.linspace(304.0, 306.0, n)
            t_ours = _common.median_time(lambda: response(program, temps), number=200)
            t_sup = _common.median_time(lambda: superop(temps), number=max(1, 64 // n))
            t_me = _common.median_time(lambda: mesolve(temps))
        rows.append({'n_temperatures': n, 'mesolve_s': t_me, 'superop_s': t_sup,
                     'ours_s': t_ours, 'speedup_vs_mesolve': t_me / t_ours,
                     'speedup_vs_superop': t_sup / t_ours})
        print(f'{n:4d} {t_me * 1e3:13.2f} {t_sup * 1e3:13.3f} {t_ours * 1e3:15.4f} '
              f'{t_me / t_ours:10.0f}x {t_sup / t_ours:10.1f}x')
    t_warm = _common.median_time(lambda: response(program, 305.0), number=200)
    print(f'ours at one repeated temperature (rates cached per T): {t_warm * 1e3:.4f} ms, '
          f'{rows[0]["superop_s"] / t_warm:.1f}x the superop baseline')
    single = rows[0]['speedup_vs_superop']
    scan = rows[-1]['speedup_vs_mesolve']
    print(f'single temperature vs the fair baseline (superop): {single:.1f}x '
          f'(aim >= {AIM_SINGLE:.0f}x: {"met" if single >= AIM_SINGLE else "MISSED"})')
    print(f'N = {SCAN_SIZES[-1]} vs mesolve: {scan:.0f}x '
          f'(aim >= {AIM_SCAN:.0f}x: {"met" if scan >= AIM_SCAN else "MISSED"}); '
          f'vs superop: {rows[-1]["speedup_vs_superop"]:.0f}x')
    temps = np.linspace(304.0, 306.0, SCAN_SIZES[-1])
    ours = response(program, temps)
    z_me = mesolve(temps)
    z_sup = superop(temps)
    dt = 1e-4
    dz_sup = (superop(temps + dt) - superop(temps - dt)) / (2 * dt)
    acc = {'max_abs_dz_mesolve': float(np.max(np.abs(ours.z - z_me))),
           'max_abs_dz_superop': float(np.max(np.abs(ours.z - z_sup))),
           'max_abs_ddz_superop_fd': float(np.max(np.abs(ours.dz_dt_per_k - dz_sup)))}
    print(f'max |z_ours - z_mesolve| = {acc["max_abs_dz_mesolve"]:.1e}, '
          f'max |z_ours - z_superop| = {acc["max_abs_dz_superop"]:.1e}')
    print(f'max |dz/dT_ours - dz/dT_superop| = {acc["max_abs_ddz_superop_fd"]:.1e} 1/K '
          f'(QuTiP by central differences, dT = 1e-4 K; |dz/dT| up to '
          f'{np.max(np.abs(ours.dz_dt_per_k)):.2f} 1/K)')
    out = {'qutip': qutip.__version__, 'program': 'd = 10, t = 3 T2* (shipped angle table)',
           'rows': rows, 'ours_repeated_temperature_s': t_warm,
           'accuracy': acc, 'speedup_single_vs_superop': single,
           'speedup_scan_vs_mesolve': scan}
    _common.write_json('bench_qutip', out)
    return out


if __name__ == '__main__':
    main()
