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
(a) z(T) of one d = 10 program: nv_core.response (closed-form Bloch maps) vs QuTiP mesolve.

The QuTiP model is written independently from the paper's Lindblad model: basis(2, 0) = |0>
(sigma_z = +1, bright); our sigma_- = |0><1| is qutip.sigmap(), our sigma_+ is
qutip.sigmam(); H = (Delta / 2) sigma_z in the rotating frame of the drive,
Delta = omega_q(T) - 2 pi f_mw; collapse operators sqrt(Gamma_down) sigma_-,
sqrt(Gamma_up) sigma_+, sqrt(Gamma_phi / 2) sigma_z from nv_core.decoherence.rates; the Euler
pulses U_k = Rz(alpha) Rx(beta) Rz(gamma) are applied as unitaries between mesolve calls.
dz/dT of the QuTiP model is a symmetric difference with dT = 1e-4 K (the paper's method).
Aim: ours >= 300x faster; prints the largest |z_ours - z_qutip| and |dz/dT| difference.
Our cost is nearly flat in the number of temperatures (vectorised) while mesolve is called
per temperature, so the ratio is printed for several scan sizes.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import numpy as np  # noqa: I100, I202
from nv_core import control
from nv_core.decoherence import rates
from nv_core.parameters import DEFAULT_PARAMETERS, TWO_PI
from nv_core.response import response
from nv_core.transduction import qubit_frequency_rad_s

#: Sizes of the temperature scan; the headline ratio is the largest (a Fig. temp_window scan).
SCAN_SIZES = (1, 8, 64)
AIM_SPEEDUP = 300.0


def qutip_z(program, temperatures, params=DEFAULT_PARAMETERS):
    """z(T) of program with QuTiP mesolve, one temperature at a time."""
    import qutip
    sz = qutip.sigmaz()
    sm_ours = qutip.sigmap()     # |0><1| in qutip's basis(2, 0) = |0> convention
    sp_ours = qutip.sigmam()

    def rz(a):
        return (-0.5j * a * qutip.sigmaz()).expm()

    def rx(b):
        return (-0.5j * b * qutip.sigmax()).expm()

    pulses = [rz(a) * rx(b) * rz(g) for a, b, g in program.angles]
    opts = {'atol': 1e-12, 'rtol': 1e-10, 'nsteps': 100000}
    out = []
    for temp in temperatures:
        r = rates(float(temp), params)
        omega = float(qubit_frequency_rad_s(float(temp), params))
        delta = omega - TWO_PI * program.mw_frequency_hz
        h = 0.5 * delta * sz
        c_ops = [np.sqrt(float(r.gamma_down)) * sm_ours, np.sqrt(float(r.gamma_up)) * sp_ours]
        if float(r.gamma_phi) > 0.0:
            c_ops.append(np.sqrt(0.5 * float(r.gamma_phi)) * sz)
        rho = qutip.ket2dm(qutip.basis(2, 0))
        rho = pulses[0] * rho * pulses[0].dag()
        for u in pulses[1:]:
            res = qutip.mesolve(h, rho, [0.0, program.tau_s], c_ops, options=opts)
            rho = res.states[-1]
            rho = u * rho * u.dag()
        out.append(qutip.expect(sz, rho))
    return np.array(out)


def main():
    """Run the benchmark and print the ratio."""
    _common.header('(a) d = 10 program: nv_core.response vs QuTiP mesolve')
    try:
        import qutip
    except ImportError:
        print('qutip is not installed: pip install qutip')
        return {}
    program = control.load_default_angle_table().lookup(10, 3.0).program()
    print(f'qutip {qutip.__version__}; program d = 10, t = 3 T2*; temperatures in [304, 306] K')
    print(f'{"N":>5} {"QuTiP z(T) [ms]":>16} {"ours z, dz/dT [ms]":>19} {"speed-up":>9}')
    speedup = 0.0
    for n in SCAN_SIZES:
        temps = np.linspace(304.0, 306.0, n)
        t_ours = _common.best_of(lambda: response(program, temps), repeats=20)
        _, t_q = _common.timed(lambda: qutip_z(program, temps))
        speedup = t_q / t_ours
        print(f'{n:5d} {t_q * 1e3:16.1f} {t_ours * 1e3:19.4f} {speedup:8.0f}x')
    print(f'speed-up at N = {SCAN_SIZES[-1]}: {speedup:.0f}x (aim >= {AIM_SPEEDUP:.0f}x: '
          f'{"met" if speedup >= AIM_SPEEDUP else "MISSED"})')
    temps = np.linspace(304.0, 306.0, SCAN_SIZES[-1])
    ours = response(program, temps)
    z_q = qutip_z(program, temps)
    dt = 1e-4
    dz_q = (qutip_z(program, temps + dt) - qutip_z(program, temps - dt)) / (2 * dt)
    dz_max = float(np.max(np.abs(ours.z - z_q)))
    ddz_max = float(np.max(np.abs(ours.dz_dt_per_k - dz_q)))
    print(f'max |z_ours - z_qutip|         = {dz_max:.2e}')
    print(f'max |dz/dT_ours - dz/dT_qutip| = {ddz_max:.2e} 1/K (QuTiP by finite differences, '
          f'dT = 1e-4 K; |dz/dT| up to {np.max(np.abs(ours.dz_dt_per_k)):.2f} 1/K)')
    return {'speedup': speedup, 'max_abs_dz': dz_max, 'max_abs_ddz': ddz_max}


if __name__ == '__main__':
    main()
