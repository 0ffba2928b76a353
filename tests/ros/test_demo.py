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
The demo (nv-demo) through real processes: a shortened scenario and a quick comparison run.

The scenario test runs the installed console script for 60 s of lab time at time_scale 6
(localisation, the hold at 304.5 K, the start of the ramp): the bag and the report are
written, the status line appears, the estimate tracks the truth, and eta_T measured from the
posterior in the hold agrees with the model's. The comparison test runs the d = 3 / 2.3 us
and d = 10 / 100 us settings with few segments and checks the measured gain against the
paper's G_rate within its statistical error, and eta_T within 10 %. The scenario also runs on
the Pulse Streamer driver on its simulated device (``--backend pulse_streamer``), with the same
checks.
"""

import json
import math
import subprocess

from ament_index_python.packages import get_package_prefix
import numpy as np
from nv_bringup import demo
from nv_recording import replay
from nv_sim_backend.sim_backend_node import build_trajectory, PARAMETERS
import pytest

#: Heavy multi-process runs: alone, after the parallel part (scripts/run_tests.sh).
pytestmark = pytest.mark.serial


def run_demo(ros_domain, tmp_path, *args, timeout=150):
    exe = f'{get_package_prefix("nv_bringup")}/lib/nv_bringup/nv-demo'
    done = subprocess.run([exe, '--quiet', *args],
                          env=ros_domain.env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout


class TestHelpers:

    def test_waypoint_parameter_selects_the_piecewise_trajectory(self):
        values = {name: spec.default for name, spec in PARAMETERS.items()}
        values['trajectory_waypoints'] = [0.0, 304.5, 10.0, 306.5, 10.0, 305.0]
        traj = build_trajectory(values, np.random.default_rng(0))
        assert traj.kind == 'piecewise'
        np.testing.assert_allclose(traj.temperature_k(5.0), 305.5, rtol=1e-15)
        assert traj.temperature_k(10.0) == 305.0

    def test_waypoints_and_a_ramp_are_refused_together(self):
        values = {name: spec.default for name, spec in PARAMETERS.items()}
        values.update(trajectory_waypoints=[0.0, 305.0], ramp_k_per_s=0.1)
        with pytest.raises(ValueError, match='at most one trajectory') as info:
            build_trajectory(values, np.random.default_rng(0))
        assert info.value.field == 'trajectory_waypoints'

    def test_holds_and_slope(self):
        points = demo.waypoint_pairs([0.0, 304.5, 30.0, 304.5, 170.0, 305.9, 195.0, 305.9,
                                      195.0, 305.64])
        np.testing.assert_allclose(demo.steepest_slope_k_per_s(points), 0.01, rtol=1e-12)
        assert demo.holds(points, 225.0, settle_s=10.0) == [
            (10.0, 30.0, 304.5), (180.0, 195.0, 305.9), (205.0, 225.0, 305.64)]

    def test_information_rate_inverts_the_kalman_update(self):
        # v_i = 1 / (1 / (v_{i-1} + 2 D dt) + I dt): the measured rate is I exactly.
        rate, drift, dt = 2.5e4, 1e-4, 0.1
        var, rows = 1e-4, []
        for i in range(50):
            var = 1.0 / (1.0 / (var + 2 * drift * dt) + rate * dt)
            rows.append({'lab_s': i * dt, 'std_k': math.sqrt(var)})
        np.testing.assert_allclose(demo.information_rate(rows, drift), rate, rtol=1e-9)

    def test_tracking_run_breaks_at_stages_and_widenings(self):
        ids = {'a': 'retune/1', 's': 'stage5/2'}
        rows = [{'content_hash': h, 'std_k': s} for h, s in (
            ('a', 0.01), ('a', 0.01), ('s', 0.05), ('a', 0.01), ('a', 0.01), ('a', 0.01),
            ('a', 0.1), ('a', 0.01))]
        run = demo.tracking_run(rows, lambda h: ids[h])
        assert run == rows[3:6]


def test_scenario_writes_bag_and_report_and_tracks(ros_domain, tmp_path):
    out = tmp_path / 'run'
    stdout = run_demo(ros_domain, tmp_path, '--out', str(out), '--lab-duration', '60',
                      '--time-scale', '6', '--status-period', '2')
    assert '[status] lab' in stdout and 'T 30' in stdout and 'truth 30' in stdout
    assert (out / 'nv' / 'metadata.yaml').is_file()
    summary = (out / 'report' / 'summary.md').read_text()
    assert '| coverage |' in summary and '## End-to-end check (nv-demo)' in summary
    assert (out / 'report' / 'estimate.png').stat().st_size > 10_000
    assert f'report: {out / "report" / "summary.md"}' in stdout
    check = json.loads((out / 'report' / 'demo_check.json').read_text())
    first = check['holds'][0]
    assert first['truth_k'] == 304.5 and first['estimates'] > 50
    # The hold after the localisation: eta_T from the posterior against the model's.
    assert 0.85 < first['eta_ratio'] < 1.15, first
    assert check['coverage'] > 0.5, check
    # The report's figures, drawn again from the bag as the report drew them: no text of any
    # figure overlaps another (matplotlib's bounding boxes).
    import matplotlib.pyplot as plt

    rec = replay.Recording(replay.Bag(str(out / 'nv')))
    summary = json.loads((out / 'report' / 'summary.json').read_text())
    figures = replay.build_figures(rec, replay.recorded_with_truth(rec), rec.fisher,
                                   replay.report.figure_model(summary))
    try:
        assert {name: replay.text_overlaps(fig) for name, fig in figures.items()} == {
            name: [] for name in replay.REPORT_FIGURES}
    finally:
        for fig in figures.values():
            plt.close(fig)


def test_scenario_on_the_pulse_streamer_driver_and_its_simulated_device(ros_domain, tmp_path):
    # The same scenario with the hardware backend in place of the simulated one (on its
    # simulated device: every program compiled, streamed, decoded and simulated): the same
    # end-to-end figures.
    out = tmp_path / 'run'
    stdout = run_demo(ros_domain, tmp_path, '--backend', 'pulse_streamer', '--out', str(out),
                      '--lab-duration', '60', '--time-scale', '6', '--status-period', '2')
    assert '(backend pulse_streamer)' in stdout and 'nv/pulse_streamer' in stdout
    assert 'nv/sim_backend' not in stdout
    check = json.loads((out / 'report' / 'demo_check.json').read_text())
    first = check['holds'][0]
    assert first['truth_k'] == 304.5 and first['estimates'] > 50
    # The programs of the hold are the ones the driver played (tau in whole ns), known by id:
    # the target's and the check blocks'.
    assert first['programs'] and all(p.startswith(('retune/', 'check/'))
                                     for p in first['programs'])
    assert any(p.startswith('retune/') for p in first['programs'])
    assert 0.85 < first['eta_ratio'] < 1.15, first
    assert check['coverage'] > 0.5, check
    assert (out / 'report' / 'estimate.png').stat().st_size > 10_000


def test_comparison_gains_against_the_paper(ros_domain, tmp_path):
    path = tmp_path / 'compare.json'
    # Three pairs: the standard error comes from the spread of the segments of each kind, and
    # from two segments (one degree of freedom) it is itself too uncertain to bound anything.
    run_demo(ros_domain, tmp_path, '--compare', '--settings', 'fast_readout,slow_readout',
             '--pairs', '3', '--segment-batches', '30', '--json', str(path), timeout=240)
    result = json.loads(path.read_text())
    for row in result['settings']:
        # The acceptance (5 %), widened by two standard errors of this short run.
        assert abs(row['measured_gain'] - row['paper_g_rate']) < (
            0.05 * row['paper_g_rate'] + 2 * row['measured_gain_stderr']), row
        for kind in ('ramsey', 'qsp'):
            assert 0.9 < row['eta_ratio'][kind] < 1.1, row
        np.testing.assert_allclose(row['model_photon_gain'], row['paper_g_rate'], rtol=1e-3)
