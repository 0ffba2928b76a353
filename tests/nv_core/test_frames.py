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

"""Rotating frame versus lab frame: the paper's lab-frame numbers after re-calibration."""

import math

import numpy as np
from nv_core import control, programs, response
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.transduction import qubit_frequency_rad_s
import pytest

T2STAR = DEFAULT_PARAMETERS.t2_star_s
T_TARGET = DEFAULT_PARAMETERS.t_target_k


@pytest.mark.parametrize('t_over_t2star', [0.5, 1.0, 2.0])
def test_ramsey_lab_frame_after_phase_calibration_equals_rotating_frame(t_over_t2star):
    t = t_over_t2star * T2STAR
    rot = control.optimize_ramsey(t)
    lab = control.optimize_ramsey(t, mw_frequency_hz=0.0)
    # The lab-frame phase omega_q t ~ 3.6e4 rad is absorbed by the readout phase.
    np.testing.assert_allclose(lab.chi_per_k, rot.chi_per_k, rtol=1e-8)


def test_ramsey_lab_frame_peak_is_the_paper_value():
    lab = control.optimize_ramsey(T2STAR, mw_frequency_hz=0.0)
    assert abs(float(lab.chi_per_k) - 10.27) < 0.005


def test_uncalibrated_lab_frame_ramsey_differs():
    # Without re-calibration the fixed phase sits elsewhere on the fringe (paper App. Ramsey
    # phase calibration): the response is not the optimum.
    opt = control.optimize_ramsey(T2STAR)
    prog = programs.ramsey(T2STAR, float(opt.phase_rad), mw_frequency_hz=0.0)
    chi = float(response.response(prog, T_TARGET).chi_per_k)
    assert chi < 0.99 * float(opt.chi_per_k)


def test_qsp_lab_frame_equals_rotating_frame_with_phases_absorbed():
    res = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, rng=np.random.default_rng(3))
    tau = res.tau_s
    theta0 = float(qubit_frequency_rad_s(T_TARGET)) * tau
    shifted = res.angles_rad.copy()
    # W(theta0 + delta) = Rz(theta0) W(delta) and Rz commutes with W: absorb Rz(theta0) into
    # the gamma angle of every block that follows a free evolution.
    shifted[1:, 2] -= theta0
    shifted = (shifted + math.pi) % (2 * math.pi) - math.pi
    rot_prog = res.program()
    lab_prog = programs.qsp(shifted.tolist(), tau, mw_frequency_hz=0.0)
    temps = np.array([304.9, 305.0, 305.1])
    a = response.response(rot_prog, temps)
    b = response.response(lab_prog, temps)
    np.testing.assert_allclose(b.z, a.z, atol=1e-8)
    np.testing.assert_allclose(b.dz_dt_per_k, a.dz_dt_per_k, rtol=1e-7)
    model = response.BlockModel(3, tau, T_TARGET, mw_frequency_hz=0.0)
    z, dz, _, _ = model.evaluate(shifted, gradient=False)
    np.testing.assert_allclose([z, dz], [res.z, res.dz_dt_per_k], rtol=1e-7, atol=1e-8)
