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
The closed loop of the sequencer: fringe windows, retunes, the localisation ladder, and the loop.

The closed-loop runs are ROS-free: the backend's sampler (:class:`SimulatedSensor`, seeded),
the estimator's filter (:class:`TemperatureFilter`, the estimator node's default prior
[295, 315] K) and :class:`LoopController`, with program switches as the node makes them: each
batch is run with the program armed at the time and enters the filter with that program.
"""

import math

import numpy as np
from nv_core.analysis import optimize_readout_phase
from nv_core.angle_table import load_default_angle_table
from nv_core.closed_loop import (first_stage_tau_s, fringe_width_k, fringe_window_k,
                                 LoopConfig, LoopController, retune_program, schedule_taus)
from nv_core.closed_loop.simulate import default_target
from nv_core.errors import OptionError
from nv_core.inference import recommended_drift_k2_per_s, TemperatureFilter
from nv_core.inference.diagnostics import fisher_diagnostics
from nv_core.programs import ramsey, resonant_frequency_hz
from nv_core.response import response
from nv_core.simulation import SimulatedSensor
from nv_core.simulation.backend import BackendLimits
from nv_core.simulation.trajectories import ConstantTrajectory, TemperatureTrajectory
from nv_core.transduction import qubit_frequency_rad_s
import pytest

T_C_K = 305.15


def target_d10(shots=10_000):
    """Return the shipped QSP d = 10 program at t = 3 T2* (the paper's Table summary)."""
    return load_default_angle_table().lookup(10, 3.0).program(shots=shots)


def phase_ramsey(tau_s, temperature_k=305.0):
    """Return the phase-optimised Ramsey program resonant at ``temperature_k``."""
    return optimize_readout_phase(ramsey(tau_s, 0.0,
                                         operating_temperature_k=temperature_k)).program


def estimate(mean_k, width_k, modes=1, main=1.0):
    """Return an estimate dict with a credible interval of ``width_k`` around ``mean_k``."""
    return {'mean_k': mean_k, 'credible_low_k': mean_k - 0.5 * width_k,
            'credible_high_k': mean_k + 0.5 * width_k, 'modes': modes,
            'main_mode_probability': main}


# ----------------------------------------------------------------------------- fringe window
class TestFringeWindow:

    @pytest.mark.parametrize('tau_s', [pytest.param(1e-6, id='1us'),
                                       pytest.param(2.32e-7, id='232ns')])
    def test_ramsey_edges_at_quarter_phase(self, tau_s):
        # z ~ -A sin(theta): the extrema sit at theta = (omega_q(T) - omega_q(T0)) tau = -+ pi/2
        # (up to the slow T-dependence of the decay envelope).
        prog = phase_ramsey(tau_s)
        low, high = fringe_window_k(prog)
        omega0 = qubit_frequency_rad_s(305.0)
        phases = [(qubit_frequency_rad_s(t) - omega0) * tau_s for t in (low, high)]
        np.testing.assert_allclose(np.abs(phases), 0.5 * math.pi, rtol=2e-3)
        assert low < 305.0 < high

    def test_d10_window_is_monotonic_and_bounded_by_extrema(self):
        prog = target_d10()
        low, high = fringe_window_k(prog)
        inside = response(prog, np.linspace(low + 1e-4, high - 1e-4, 2001)).dz_dt_per_k
        assert np.all(np.sign(inside) == np.sign(inside[1000]))
        np.testing.assert_allclose(response(prog, np.array([low, high])).dz_dt_per_k, 0.0,
                                   atol=1e-6 * abs(float(inside[1000])))
        beyond = response(prog, np.array([low - 2e-3, high + 2e-3])).dz_dt_per_k
        assert np.all(np.sign(beyond) != np.sign(inside[1000]))
        # Narrower than the 1 us Ramsey window, about pi / (kappa t_eff) (t_eff = 2.32 us).
        assert 0.10 < fringe_width_k(prog) < 0.13 < fringe_width_k(phase_ramsey(1e-6))

    def test_program_at_an_extremum_sits_on_the_window_edge(self):
        # Ramsey with phase 0 resonant at T0: z ~ -cos(theta) has its extremum at T0 (its
        # slope there comes only from the decay envelope), so T0 is an edge of the window.
        prog = ramsey(1e-6, 0.0, operating_temperature_k=305.0)
        low, high = fringe_window_k(prog)
        assert min(305.0 - low, high - 305.0) < 1e-3
        np.testing.assert_allclose(high - low, fringe_width_k(phase_ramsey(1e-6)), rtol=0.05)


# ----------------------------------------------------------------------------- retune
class TestRetuneProgram:

    def test_ramsey_rebuilt_on_the_steepest_point(self):
        old = phase_ramsey(1e-6, 305.0)
        edge = fringe_window_k(old)[1]           # the old program's fringe extremum
        new = retune_program(old, edge)
        assert new.operating_temperature_k == edge
        assert new.mw_frequency_hz == resonant_frequency_hz(edge)
        assert new.content_hash() != old.content_hash()
        res = response(new, edge)
        np.testing.assert_allclose(float(res.z), 0.0, atol=1e-3)
        best = optimize_readout_phase(new)
        np.testing.assert_allclose(abs(float(res.dz_dt_per_k)), best.chi_per_k, rtol=1e-9)
        # Left where it was, the old program is insensitive there.
        assert abs(float(response(old, edge).dz_dt_per_k)) < 1e-6 * best.chi_per_k

    def test_qsp_keeps_its_angles_and_its_working_point(self):
        old = target_d10()
        new = retune_program(old, 305.6)
        assert new.euler_rad == old.euler_rad and new.tau_s == old.tau_s
        assert new.shots == old.shots and new.t_init_s == old.t_init_s
        z0 = float(response(old, 305.0).z)
        np.testing.assert_allclose(float(response(new, 305.6).z), z0, atol=2e-3)
        # The slope follows kappa(T): same response in theta, rescaled.
        low, high = fringe_window_k(new)
        assert low < 305.6 < high


# ----------------------------------------------------------------------------- schedule
class TestShortestTau:
    """A backend's shortest tau (min_tau_s) against the ladder's first stage."""

    def test_a_first_stage_above_the_shortest_tau_passes(self):
        config = LoopConfig(target=target_d10(), min_tau_s=12e-9)     # tau_0 = 12.9 ns
        assert config.taus()[0] >= 12e-9

    def test_the_range_it_names_is_playable(self):
        # The range the refusal names: a ladder over it starts at >= min_tau_s, and over a
        # range 5 % wider it would not (the range is the widest, not just a safe one).
        low, high = LoopConfig(target=target_d10()).coverable_range_k(80e-9)
        assert low < 305.0 < high
        config = LoopConfig(target=target_d10(), min_tau_s=80e-9, search_low_k=low,
                            search_high_k=high)
        assert config.taus()[0] >= 80e-9 * (1 - 1e-9)
        margin = 0.05 * (high - low)
        wider = LoopConfig(target=target_d10(), search_low_k=low - margin,
                           search_high_k=high + margin)
        assert wider.taus()[0] < 80e-9


class TestShortestTauErrors:

    def test_a_first_stage_below_the_shortest_tau_is_refused_with_the_range(self):
        with pytest.raises(OptionError, match=r'min_tau_s: the first localisation stage needs '
                           r'tau 1\.289e-08 s .* covers \[303\.6\d, 306\.0\d\] K'):
            LoopConfig(target=target_d10(), min_tau_s=80e-9)

    def test_negative(self):
        with pytest.raises(OptionError):
            LoopConfig(target=target_d10(), min_tau_s=-1e-9)


class TestSchedule:

    def test_geometric_ladder(self):
        taus = schedule_taus(1e-8, 2.0, 1e-6)
        np.testing.assert_allclose(np.array(taus[1:-1]) / np.array(taus[:-2]), 2.0)
        assert taus[0] == 1e-8 and taus[-1] == 1e-6
        assert math.sqrt(2.0) <= taus[-1] / taus[-2] < 2.0 * math.sqrt(2.0)

    def test_default_ladder_covers_the_search_range(self):
        ctrl = LoopController(LoopConfig(target=target_d10()))
        taus = ctrl.taus
        assert taus[-1] == pytest.approx(1e-6)              # T2* / 2
        np.testing.assert_allclose(taus[0], first_stage_tau_s(305.0, 295.0, 315.0))
        assert 1e-8 < taus[0] < 2e-8
        low, high = fringe_window_k(ctrl.stage_at(0, 305.0))
        assert low < 295.0 and high > 315.0
        widths = [ctrl.width(ctrl.stage_at(k, 305.0)) for k in range(len(taus))]
        assert all(a > b for a, b in zip(widths, widths[1:]))
        assert widths[-1] > fringe_width_k(target_d10())

    def test_stages_carry_the_target_timing(self):
        target = target_d10(shots=777).replace(t_init_s=3e-6, t_dose_s=2e-5)
        stage = LoopController(LoopConfig(target=target)).stage_at(2, 304.5)
        assert stage.protocol == 'ramsey' and stage.shots == 777
        assert (stage.t_init_s, stage.t_dose_s, stage.t_p_s) == (3e-6, 2e-5, target.t_p_s)
        assert stage.operating_temperature_k == 304.5


# ----------------------------------------------------------------------------- decisions
def tracking_controller(**options):
    """
    Return a controller brought to tracking at 305.0 K by one narrow estimate at t = 1 s.

    Without check blocks unless ``check_interval_s`` is given (:class:`TestCheckBlocks`).
    """
    options.setdefault('min_retune_interval_s', 0.2)
    options.setdefault('check_interval_s', 0.0)
    ctrl = LoopController(LoopConfig(target=target_d10(), **options))
    ctrl.start(0.0)
    program = ctrl.on_estimate(estimate(305.0, 0.02), 1.0)
    assert ctrl.state == 'tracking' and program.operating_temperature_k == 305.0
    return ctrl


class TestRetuneRule:

    def test_threshold(self):
        ctrl = tracking_controller()
        threshold = 0.1 * ctrl.width(ctrl.program)
        assert ctrl.on_estimate(estimate(305.0 + 0.9 * threshold, 0.02), 2.0) is None
        assert ctrl.reason.startswith('tracking: offset')
        new = ctrl.on_estimate(estimate(305.0 + 1.1 * threshold, 0.02), 3.0)
        assert new is not None and ctrl.reason.startswith('retune')
        assert new.operating_temperature_k == 305.0 + 1.1 * threshold

    def test_threshold_is_a_fraction_of_the_window(self):
        ctrl = tracking_controller(retune_fraction=0.3)
        threshold = 0.3 * ctrl.width(ctrl.program)
        assert ctrl.on_estimate(estimate(305.0 - 0.95 * threshold, 0.02), 2.0) is None
        assert ctrl.on_estimate(estimate(305.0 - 1.05 * threshold, 0.02), 3.0) is not None

    def test_rate_limit(self):
        ctrl = tracking_controller(min_retune_interval_s=0.5)
        step = 0.2 * ctrl.width(ctrl.program)
        first = ctrl.on_estimate(estimate(305.0 + step, 0.02), 2.0)
        assert first is not None
        assert ctrl.on_estimate(estimate(305.0 + 2 * step, 0.02), 2.3) is None
        assert 'rate-limited' in ctrl.reason
        second = ctrl.on_estimate(estimate(305.0 + 2 * step, 0.02), 2.5)
        assert second is not None and second.content_hash() != first.content_hash()
        assert ctrl.retunes == 3          # hand-over, two retunes

    def test_hysteresis(self):
        ctrl = tracking_controller()
        threshold = 0.1 * ctrl.width(ctrl.program)
        moved = 305.0 + 1.5 * threshold
        new = ctrl.on_estimate(estimate(moved, 0.02), 2.0)
        assert new.operating_temperature_k == moved           # to the estimate itself
        # Half-way back is within the threshold of the new centre: no re-trigger.
        assert ctrl.on_estimate(estimate(305.0 + 0.75 * threshold, 0.02), 3.0) is None
        assert ctrl.program is new
        back = ctrl.on_estimate(estimate(305.0, 0.02), 4.0)
        assert back is not None and back.operating_temperature_k == 305.0

    def test_every_retune_is_a_new_program(self):
        ctrl = tracking_controller(min_retune_interval_s=0.0)
        step = 0.15 * ctrl.width(ctrl.program)
        hashes = {ctrl.program.content_hash()}
        for i in range(1, 6):
            prog = ctrl.on_estimate(estimate(305.0 + i * step, 0.02), 1.0 + i)
            hashes.add(prog.content_hash())
            np.testing.assert_allclose(prog.mw_frequency_hz,
                                       resonant_frequency_hz(305.0 + i * step))
        assert len(hashes) == 6

    @pytest.mark.parametrize('est, word', [
        pytest.param(estimate(305.0, 0.02, modes=2, main=0.6), 'modes', id='multimodal'),
        pytest.param(estimate(305.0, 0.5), 'credible width', id='widened'),
        pytest.param(estimate(305.3, 0.02), 'outside the fringe window', id='jump'),
    ])
    def test_lost_lock_goes_back_to_localisation(self, est, word):
        ctrl = tracking_controller()
        program = ctrl.on_estimate(est, 1.01)          # at once: not rate-limited
        assert ctrl.state == 'localising' and program is ctrl.program
        assert program.protocol == 'ramsey' and 'lost lock' in ctrl.reason
        assert word in ctrl.reason
        # Re-entered at the longest stage the estimate fits into.
        width = est['credible_high_k'] - est['credible_low_k']
        if est['modes'] == 1:
            assert width < 0.5 * ctrl.width(program)
            if ctrl.stage + 1 < len(ctrl.taus):
                longer = ctrl.stage_at(ctrl.stage + 1, est['mean_k'])
                assert width >= 0.5 * ctrl.width(longer)
        else:
            assert ctrl.stage == 0

    def test_small_second_mode_keeps_the_lock(self):
        ctrl = tracking_controller()
        assert ctrl.on_estimate(estimate(305.0, 0.02, modes=2, main=0.95), 2.0) is None
        assert ctrl.state == 'tracking'


class TestCheckBlocks:

    def test_a_check_block_runs_every_interval_then_the_target_again(self):
        ctrl = tracking_controller(check_interval_s=2.0)
        target = ctrl.program
        assert ctrl.on_estimate(estimate(305.0, 0.02), 2.9) is None      # 1.9 s tracked
        check = ctrl.on_estimate(estimate(305.0, 0.02), 3.0)
        assert check.protocol == 'ramsey' and check.tau_s == ctrl.taus[0]
        assert check.operating_temperature_k == 305.0 and ctrl.checking
        assert ctrl.state == 'tracking' and ctrl.tracked is target and ctrl.checks == 1
        assert ctrl.reason.startswith('check: stage 0')
        assert ctrl.on_estimate(estimate(305.0, 0.02), 3.19) is None     # the block runs
        back = ctrl.on_estimate(estimate(305.0, 0.02), 3.2)
        assert back is target and not ctrl.checking
        assert ctrl.reason.startswith('check done')
        # The next block 2 s after this one ended, on the next stage of the cycle.
        assert ctrl.on_estimate(estimate(305.0, 0.02), 5.19) is None
        second = ctrl.on_estimate(estimate(305.0, 0.02), 5.2)
        assert second.tau_s == ctrl.taus[ctrl.config.check_stages[1]]

    def test_the_target_comes_back_retuned_if_the_estimate_moved(self):
        ctrl = tracking_controller(check_interval_s=2.0)
        ctrl.on_estimate(estimate(305.0, 0.02), 3.0)
        moved = 305.0 + 0.3 * ctrl.width(ctrl.tracked)
        back = ctrl.on_estimate(estimate(moved, 0.02), 3.3)
        assert back.protocol == 'qsp' and back.operating_temperature_k == moved
        assert ctrl.tracked is back

    def test_the_lost_lock_rules_look_at_the_target_during_a_block(self):
        # The check's window is ~20 K wide; an estimate outside the target's window is a
        # lost lock all the same, and ends the block.
        ctrl = tracking_controller(check_interval_s=2.0)
        ctrl.on_estimate(estimate(305.0, 0.02), 3.0)
        program = ctrl.on_estimate(estimate(305.3, 0.02), 3.05)
        assert ctrl.state == 'localising' and 'outside the fringe window' in ctrl.reason
        assert not ctrl.checking and ctrl.tracked is None and program.protocol == 'ramsey'

    def test_no_checks_when_the_interval_is_zero(self):
        ctrl = tracking_controller(check_interval_s=0.0)
        assert all(ctrl.on_estimate(estimate(305.0, 0.02), t) is None
                   for t in np.arange(1.5, 30.0, 0.5))
        assert ctrl.checks == 0

    @pytest.mark.parametrize('options', [
        pytest.param({'check_interval_s': -1.0}, id='negative-interval'),
        pytest.param({'check_s': 0.0}, id='zero-block'),
        pytest.param({'check_stages': ()}, id='no-stage'),
        pytest.param({'check_stages': (0, 99)}, id='beyond-the-ladder'),
        pytest.param({'check_stages': (0.5,)}, id='not-an-integer'),
        pytest.param({'check_stages': 'ab'}, id='a-string'),
    ])
    def test_bad_check_options_are_refused(self, options):
        with pytest.raises(OptionError, match='check_'):
            LoopConfig(target=target_d10(), **options)


class TestLocalisation:

    def test_start_at_stage_zero_on_the_target_point(self):
        ctrl = LoopController(LoopConfig(target=target_d10()))
        program = ctrl.start(0.0)
        assert (ctrl.state, ctrl.stage) == ('localising', 0)
        assert program.tau_s == ctrl.taus[0] and program.operating_temperature_k == 305.0

    def test_advance_skips_to_the_longest_fitting_stage(self):
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        width3 = ctrl.width(ctrl.stage_at(3, 304.6))
        width4 = ctrl.width(ctrl.stage_at(4, 304.6))
        w = 0.5 * (0.5 * width3 + 0.5 * width4)
        program = ctrl.on_estimate(estimate(304.6, w), 1.0)
        assert ctrl.stage == 3 and program.tau_s == ctrl.taus[3]
        assert program.operating_temperature_k == 304.6

    def test_no_advance_while_multimodal(self):
        # A second mode above 1e-3 blocks the hand-over (main 0.995 handed over before the
        # rule of issue 19: main >= 0.999); stage 0 advances from main 0.99 on (a second
        # mode there is inherited: a longer stage removes it), other stages need 0.999.
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        assert ctrl.on_estimate(estimate(304.6, 0.01, modes=3, main=0.8), 1.0) is None
        assert ctrl.stage == 0
        program = ctrl.on_estimate(estimate(304.6, 0.01, modes=3, main=0.995), 2.0)
        assert ctrl.state == 'localising' and ctrl.stage == len(ctrl.taus) - 1
        assert program.protocol == 'ramsey' and program.tau_s == ctrl.taus[-1]
        # There, still multimodal: one stage down (a stage's own aliases need a shorter one).
        program = ctrl.on_estimate(estimate(304.6, 0.01, modes=3, main=0.995), 3.0)
        assert ctrl.state == 'localising' and ctrl.stage == len(ctrl.taus) - 2
        assert program.tau_s == ctrl.taus[-2]
        assert ctrl.on_estimate(estimate(304.6, 0.01, modes=3, main=0.9995), 4.0) is not None
        assert ctrl.state == 'tracking'

    def test_modes_inside_one_window_of_a_longer_stage_advance_to_it(self):
        # After a jump the widened posterior can hold several modes a few tenths of a
        # kelvin apart (the replayed batches); the next stage, if its window holds the outer
        # (99.9 %) interval, every mode, tells them apart: the ladder advances to it instead
        # of waiting at stage 0 for main mode 0.99, one stage per decision (the short stages
        # are those the filter's jump scan weighs). Without the outer interval it waits.
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        width3 = ctrl.width(ctrl.stage_at(3, 301.0))
        est = dict(estimate(301.0, 0.3 * width3, modes=4, main=0.6),
                   outer_low_k=301.0 - 0.3 * width3, outer_high_k=301.0 + 0.3 * width3)
        for stage in (1, 2):
            program = ctrl.on_estimate(est, float(stage))
            assert ctrl.stage == stage and program.tau_s == ctrl.taus[stage]
            low, high = ctrl.window(program)
            assert low < est['outer_low_k'] and est['outer_high_k'] < high
            assert 'all 4 modes fit stage' in ctrl.reason
        # Stage 3's window does not hold it (lopsided at 301 K): stage 2 keeps running.
        low, high = ctrl.window(ctrl.stage_at(3, 301.0))
        assert not low < est['outer_low_k'] < est['outer_high_k'] < high
        assert ctrl.on_estimate(est, 3.0) is None and ctrl.stage == 2
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        program = ctrl.on_estimate(estimate(301.0, 0.3 * width3, modes=4, main=0.6), 1.0)
        assert ctrl.stage == 0 and program.tau_s == ctrl.taus[0]    # stage 0, recentred

    def test_a_restarted_estimators_inherited_alias_leaves_stage_0(self):
        # The ROS fault test: after the estimator's restart the posterior (the target's
        # batches, then stage 0's) was 305.0189 +- 0.0122 K with 2 modes, main 0.99; stage 0
        # kept running. It now advances to a stage that tells the target's aliases apart.
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        est = {'mean_k': 305.0189, 'credible_low_k': 305.0182, 'credible_high_k': 305.0216,
               'modes': 2, 'main_mode_probability': 0.99}
        program = ctrl.on_estimate(est, 1.0)
        assert program is not None and ctrl.stage > 0 and ctrl.state == 'localising'

    def test_step_down_when_multimodal_at_a_stage(self):
        # The livelock of issue 19: stage 3 inherits a 2.2 % mode at one of its aliases and
        # cannot tell them apart; the ladder now steps down (one stage per decision) and
        # climbs again once the posterior is unimodal.
        ctrl = LoopController(LoopConfig(target=target_d10(), localisation='ladder'))
        ctrl.start(0.0)
        # Stage 3's window at 299 K is lopsided ([T - 20, T + 4.1] K): an interval fits it
        # (and is too wide for stage 4's 8.2 K) if it reaches 0.9 of the way to its edge.
        low3, high3 = ctrl.window(ctrl.stage_at(3, 299.0))
        fit3 = 0.9 * 2.0 * min(299.0 - low3, high3 - 299.0)
        assert fit3 < 0.5 * (high3 - low3)
        ctrl.on_estimate(estimate(299.0, fit3), 1.0)
        assert ctrl.stage == 3
        stuck = estimate(299.0, 0.9 * fit3, modes=2, main=0.978)
        program = ctrl.on_estimate(stuck, 2.0)
        assert ctrl.stage == 2 and program.tau_s == ctrl.taus[2]
        assert 'down to stage 2' in ctrl.reason
        ctrl.on_estimate(stuck, 3.0)
        assert ctrl.stage == 1
        program = ctrl.on_estimate(estimate(299.0, fit3), 4.0)
        assert ctrl.stage == 3 and program.tau_s == ctrl.taus[3]

    def test_no_step_below_stage_zero(self):
        ctrl = LoopController(LoopConfig(target=target_d10(), localisation='ladder'))
        ctrl.start(0.0)
        assert ctrl.on_estimate(estimate(305.0, 3.0, modes=2, main=0.9), 1.0) is None
        assert ctrl.stage == 0

    def test_handover_threshold(self):
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        w_target = ctrl.width(ctrl.target_at(304.4))
        ctrl.on_estimate(estimate(304.4, 0.8 * w_target), 1.0)
        assert ctrl.state == 'localising' and ctrl.stage == len(ctrl.taus) - 1
        # 0.7 W: narrow enough, but widened by the margin (1.68) it pokes out of the window.
        assert ctrl.on_estimate(estimate(304.4, 0.7 * w_target), 2.0) is None
        assert ctrl.state == 'localising'
        program = ctrl.on_estimate(estimate(304.4, 0.55 * w_target), 3.0)
        assert ctrl.state == 'tracking' and ctrl.stage is None
        assert program.protocol == 'qsp' and program.operating_temperature_k == 304.4

    def test_handover_on_the_outer_interval(self):
        # With the estimate's outer (99.9 %) interval the hand-over needs it inside the
        # window, not the Gaussian widening: a skewed posterior whose tail leaves the
        # window is kept localising although the widened credible interval would fit.
        ctrl, margin = (LoopController(LoopConfig(target=target_d10())) for _ in range(2))
        ctrl.start(0.0)
        margin.start(0.0)
        low, high = ctrl.window(ctrl.target_at(304.4))
        narrow = estimate(304.4, 0.3 * (high - low))
        margin.on_estimate(narrow, 1.0)
        assert margin.state == 'tracking'                        # the margin rule: fits
        # A tail longer than the window: no working point's window holds it.
        skewed = dict(narrow, outer_low_k=narrow['credible_low_k'] - 0.001,
                      outer_high_k=narrow['credible_low_k'] + 1.2 * (high - low))
        program = ctrl.on_estimate(skewed, 1.0)
        assert ctrl.state == 'localising' and (program is None or program.protocol == 'ramsey')
        inside = dict(narrow, outer_low_k=low + 0.001, outer_high_k=high - 0.001)
        program = ctrl.on_estimate(inside, 2.0)
        assert ctrl.state == 'tracking' and program.operating_temperature_k == 304.4

    @pytest.mark.parametrize('outer', [pytest.param((0.0, 0.0), id='zeros'),
                                       pytest.param((math.nan, math.nan), id='nan')])
    def test_outer_interval_not_set_falls_back_to_the_margin(self, outer):
        # A message's default zeros (a publisher without the field) or NaN (an estimate read
        # from an older recording) do not hold the credible interval: the margin rule.
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        w_target = ctrl.width(ctrl.target_at(304.4))
        est = dict(estimate(304.4, 0.55 * w_target), outer_low_k=outer[0],
                   outer_high_k=outer[1])
        assert ctrl.on_estimate(est, 1.0).protocol == 'qsp' and ctrl.state == 'tracking'

    def test_handover_off_the_mean_where_the_window_is_lopsided(self):
        # Far from T_c the target's window retuned at T is lopsided about T (auto target at
        # 296 K: [T - 1.2, T + 2.5] K): the hand-over retunes it at a working point whose
        # window holds the estimate's reach, and tracking keeps that point until the window
        # at the mean would hold it too.
        target = default_target()
        ctrl = LoopController(LoopConfig(target=target))
        at_mean = ctrl.target_at(296.8)
        low, high = ctrl.window(at_mean)
        assert 296.8 - low < 0.5 * (high - low)                  # lopsided
        est = dict(estimate(296.8, 1.6), outer_low_k=295.2, outer_high_k=297.6)
        assert not low < 295.2                                   # not at the mean
        program, fits = ctrl.working_point(est)
        assert fits and program.operating_temperature_k < 296.8
        w_low, w_high = ctrl.window(program)
        assert w_low < 295.2 and 297.6 < w_high
        ctrl.start(0.0)
        handed = ctrl.on_estimate(est, 1.0)
        assert ctrl.state == 'tracking'
        assert handed.operating_temperature_k == program.operating_temperature_k
        # The same estimate later: the working point is kept (no retune to the mean).
        assert ctrl.on_estimate(est, 2.0) is None and 'kept' in ctrl.reason
        # Once narrow enough for the window at the mean: retuned to it.
        settled = dict(estimate(296.8, 0.2), outer_low_k=296.6, outer_high_k=297.0)
        assert ctrl.on_estimate(settled, 3.0).operating_temperature_k == 296.8

    def test_a_stage_is_recentred_when_the_interval_leaves_its_window(self):
        # Stage 5 at 314.3 K spans [312.7, 334.3] K: a posterior moved 1.1 K down (less than
        # 0.1 W = 2.2 K) but reaching beyond the window's low edge is recentred at once
        # (seen: 8 s on that edge before the rule, where the stage learns nothing).
        ctrl = LoopController(LoopConfig(target=default_target()))
        ctrl.start(0.0)
        ctrl.on_estimate(estimate(314.3, 1.9), 1.0)
        assert ctrl.stage == 5
        low, high = ctrl.window(ctrl.program)
        moved = estimate(313.2, 1.5)
        assert moved['credible_low_k'] < low and 314.3 - 313.2 < 0.1 * (high - low)
        program = ctrl.on_estimate(moved, 2.0)
        assert ctrl.stage == 5 and program.operating_temperature_k == 313.2
        assert 'beyond its window' in ctrl.reason

    def test_stage_changes_are_rate_limited(self):
        ctrl = LoopController(LoopConfig(target=target_d10(), min_retune_interval_s=1.0))
        ctrl.start(0.0)
        assert ctrl.on_estimate(estimate(304.6, 0.05), 0.5) is None
        assert 'rate-limited' in ctrl.reason and ctrl.stage == 0
        assert ctrl.on_estimate(estimate(304.6, 0.05), 1.0) is not None

    def test_centres_are_clipped_into_the_search_range(self):
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        program = ctrl.on_estimate(estimate(330.0, 4.0), 1.0)
        assert program.operating_temperature_k == 315.0

    def test_estimate_as_an_object(self):
        class Message:
            mean_k, credible_low_k, credible_high_k = 304.4, 304.39, 304.41
            modes, main_mode_probability = 1, 1.0

        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        assert ctrl.on_estimate(Message(), 1.0).protocol == 'qsp'


class TestErrors:

    def test_estimate_before_start(self):
        ctrl = LoopController(LoopConfig(target=target_d10()))
        with pytest.raises(OptionError):
            ctrl.on_estimate(estimate(305.0, 0.1), 0.0)

    def test_missing_field(self):
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        bad = estimate(305.0, 0.1)
        del bad['modes']
        with pytest.raises(OptionError):
            ctrl.on_estimate(bad, 1.0)
        assert ctrl.state == 'localising' and ctrl.stage == 0

    def test_non_finite_field(self):
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        with pytest.raises(OptionError):
            ctrl.on_estimate(estimate(float('nan'), 0.1), 1.0)

    @pytest.mark.parametrize('options', [
        pytest.param({'localisation': 'greedy'}, id='localisation'),
        pytest.param({'design_horizon_s': -1.0}, id='horizon'),
        pytest.param({'handover_alias_probability': 0.5}, id='alias'),
        pytest.param({'retune_fraction': 0.0}, id='retune-zero'),
        pytest.param({'retune_fraction': 0.5}, id='retune-half'),
        pytest.param({'min_retune_interval_s': -1.0}, id='interval'),
        pytest.param({'tau_ratio': 1.0}, id='ratio'),
        pytest.param({'search_low_k': 310.0, 'search_high_k': 300.0}, id='range'),
        pytest.param({'handover_fraction': 0.9, 'lost_width_fraction': 0.8}, id='hysteresis'),
        pytest.param({'first_tau_s': 0.0}, id='first-tau'),
        pytest.param({'stage_shots': 0}, id='shots'),
        pytest.param({'target_builder': 3}, id='builder'),
    ])
    def test_bad_config(self, options):
        with pytest.raises(OptionError):
            LoopConfig(target=target_d10(), **options)

    def test_target_must_be_a_program(self):
        with pytest.raises(OptionError):
            LoopConfig(target=target_d10().to_dict())


# ----------------------------------------------------------------------------- the loop
class HoldThenRamp(TemperatureTrajectory):
    """T(t) = T0 until t_ramp, then T0 + r (t - t_ramp)."""

    kind = 'hold_then_ramp'

    def __init__(self, temperature_k, ramp_start_s, rate_k_per_s):
        self.temperature0_k = temperature_k
        self.ramp_start_s = ramp_start_s
        self.rate_k_per_s = rate_k_per_s

    def _value(self, t):
        return self.temperature0_k + self.rate_k_per_s * max(0.0, t - self.ramp_start_s)


RAMP_K_PER_S = 0.05
HOLD_S = 5.0
RAMP_S = 30.0
START_K = 305.0 - 0.6


@pytest.fixture(scope='module')
def closed_loop_run():
    """Run the loop: 0.6 K below the target's point for 5 s, then 0.05 K/s for 30 s."""
    target = target_d10()
    ctrl = LoopController(LoopConfig(target=target))
    # The filter's drift for the ramp, from the target's information rate at T_c (the
    # sequencer knows the target and could set it on the estimator).
    info = fisher_diagnostics(ctrl.target_at(T_C_K), T_C_K).info_per_second_k2_s
    filt = TemperatureFilter(295.0, 315.0,
                             drift_k2_per_s=recommended_drift_k2_per_s(RAMP_K_PER_S, info))
    clock = [0.0]
    # The backend's own rate limit on the lab clock: every program must be accepted.
    sensor = SimulatedSensor(HoldThenRamp(START_K, HOLD_S, RAMP_K_PER_S),
                             np.random.default_rng(20260309),
                             limits=BackendLimits(max_programs_per_s=10.0),
                             clock=lambda: clock[0])
    sensor.arm(ctrl.start(0.0))
    rows, programs = [], [sensor.armed.program]
    while sensor.lab_time_s < HOLD_S + RAMP_S:
        batch = sensor.run()
        clock[0] = batch.lab_end_s
        filt.update(sensor.armed.program, batch.histogram, lab_time_end_s=batch.lab_end_s)
        est = filt.summary()
        new = ctrl.on_estimate(est, batch.lab_end_s)
        rows.append((batch.lab_end_s, batch.true_temperature_k, est.mean_k, est.credible_low_k,
                     est.credible_high_k, est.modes, ctrl.state))
        if new is not None:
            sensor.arm(new)
            programs.append(new)
    return rows, programs


class TestClosedLoop:

    def test_localises_then_tracks(self, closed_loop_run):
        rows, programs = closed_loop_run
        states = [r[6] for r in rows]
        first = states.index('tracking')
        assert rows[first][0] < 3.0                        # lab seconds to localise
        assert all(s == 'tracking' for s in states[first:])
        # The ladder ran Ramsey stages of growing tau, then the d = 10 target, interrupted
        # by check blocks (a short-tau stage every 2 s, then the target again).
        first_target = next(i for i, p in enumerate(programs) if p.protocol == 'qsp')
        stages = [p.tau_s for p in programs[:first_target]]
        assert len(set(stages)) >= 4 and stages == sorted(stages)
        ctrl = LoopController(LoopConfig(target=target_d10()))
        checks = {ctrl.taus[k] for k in ctrl.config.check_stages}
        after = programs[first_target:]
        assert all(p.protocol == 'qsp' and p.depth == 10 or p.protocol == 'ramsey'
                   and p.tau_s in checks for p in after)
        # Each check block is followed by the target.
        assert all(b.protocol == 'qsp' for a, b in zip(after, after[1:])
                   if a.protocol == 'ramsey')
        tracked = HOLD_S + RAMP_S - rows[first][0]
        # One block per check_interval_s (2 s) after the end of the last (0.2 s long).
        assert abs(sum(p.protocol == 'ramsey' for p in after) - tracked / 2.2) <= 2
        # It began beyond one fringe of the target: the first target window misses 305 K.
        low, high = fringe_window_k(target_d10())
        assert not low <= START_K <= high

    def test_converges_within_the_credible_interval(self, closed_loop_run):
        rows, _ = closed_loop_run
        first = [r[6] for r in rows].index('tracking')
        hold = [r for r in rows[first:] if r[0] < HOLD_S]
        covered = [lo <= t <= hi for _, t, _, lo, hi, _, _ in hold]
        assert np.mean(covered) > 0.9
        _, truth, mean, low, high, modes, _ = hold[-1]
        assert low <= truth <= high and modes == 1
        assert abs(mean - truth) < 0.05

    def test_follows_the_ramp_without_losing_lock(self, closed_loop_run):
        rows, programs = closed_loop_run
        ramp = [r for r in rows if r[0] > HOLD_S]
        truths = np.array([r[1] for r in ramp])
        assert truths[0] < T_C_K - 0.5 and truths[-1] > T_C_K + 0.5
        err = np.array([abs(r[2] - r[1]) for r in ramp])
        widths = np.array([r[4] - r[3] for r in ramp])
        assert np.all(err < 3.0 * widths)
        assert all(r[6] == 'tracking' for r in ramp)
        covered = np.mean([lo <= t <= hi for _, t, _, lo, hi, _, _ in ramp])
        assert covered > 0.9
        # The working point followed: retuned programs spread along the ramp, all distinct
        # (after a check block the target comes back unchanged unless a retune is due).
        targets = [p for p in programs if p.protocol == 'qsp']
        points = [p.operating_temperature_k for p in targets]
        assert max(points) > truths[-1] - 0.1 and len(points) > 30
        moves = [b for a, b in zip(targets, targets[1:]) if a.content_hash() != b.content_hash()]
        assert len({p.content_hash() for p in moves}) == len(moves) > 30


# ----------------------------------------------------------------------------- the design
def gaussian_posterior(modes, sd_k=0.005, points=256):
    """Return (x, mass) of Gaussian modes [(centre [K], probability), ...] of one sd."""
    xs, ms = [], []
    for centre, prob in modes:
        x = np.linspace(centre - 8.0 * sd_k, centre + 8.0 * sd_k, points)
        m = np.exp(-0.5 * ((x - centre) / sd_k) ** 2)
        xs.append(x)
        ms.append(prob * m / m.sum())
    return np.concatenate(xs), np.concatenate(ms)


class TestDesignLocalisation:

    def test_default_is_the_ladder(self):
        # The bench's verdict (config's module docstring): the ladder's tail is shorter.
        assert LoopConfig(target=target_d10()).localisation == 'ladder'

    def test_without_posterior_the_ladder(self):
        ladder = LoopController(LoopConfig(target=target_d10(), localisation='ladder'))
        design = LoopController(LoopConfig(target=target_d10(), localisation='design'))
        for ctrl in (ladder, design):
            ctrl.start(0.0)
            ctrl.on_estimate(estimate(304.6, 0.4), 1.0)
        assert design.stage == ladder.stage and design.design is None
        assert design.program.content_hash() == ladder.program.content_hash()

    def test_picks_the_most_information_per_second(self):
        ctrl = LoopController(LoopConfig(target=target_d10(), localisation='design'))
        ctrl.start(0.0)
        x = np.linspace(295.0, 315.0, 1024)
        mass = np.exp(-0.5 * ((x - 302.0) / 1.0) ** 2)
        program = ctrl.on_estimate(estimate(302.0, 3.9), 1.0, posterior=(x, mass))
        best = ctrl.design.best
        rates = [c.rate_nats_per_s for c in ctrl.design.candidates]
        assert best.rate_nats_per_s == max(rates) and len(rates) == len(ctrl.design_taus) + 1
        assert program.protocol == 'ramsey' and program.tau_s == best.program.tau_s
        assert program.tau_s in ctrl.design_taus and program.operating_temperature_k == 302.0
        assert ctrl.reason.startswith('localising: design: Ramsey')
        # The block is what runs until the next decision (the rate limit, 0.2 s).
        assert 0.2 <= best.lab_time_s < 0.2 + best.program.shots * best.program.cycle_time_s
        assert ctrl.taus[ctrl.stage] <= program.tau_s < (
            ctrl.taus[ctrl.stage + 1] if ctrl.stage + 1 < len(ctrl.taus) else math.inf)

    def test_keeps_the_running_program_when_it_is_the_choice(self):
        ctrl = LoopController(LoopConfig(target=target_d10(), localisation='design'))
        ctrl.start(0.0)
        x = np.linspace(295.0, 315.0, 1024)
        mass = np.exp(-0.5 * ((x - 302.0) / 1.0) ** 2)
        first = ctrl.on_estimate(estimate(302.0, 3.9), 1.0, posterior=(x, mass))
        assert first is not None
        assert ctrl.on_estimate(estimate(302.0, 3.9), 2.0, posterior=(x, mass)) is None
        assert 'keeping the running program' in ctrl.reason

    @pytest.mark.parametrize('alias, limit', [
        pytest.param(1e-4, 1e-5, id='1e-4-limit-1e-5'),
        pytest.param(2e-3, LoopConfig.handover_alias_probability, id='2e-3-default')])
    def test_no_handover_to_an_alias(self, alias, limit):
        # The main mode is narrow enough for the target, but a mode one fringe period of
        # ladder stage 3 away holds ``alias`` (above the limit, default 1e-3): no
        # hand-over; the design asks which fringe holds T, with a tau that sees the two
        # modes differently.
        ctrl = LoopController(LoopConfig(target=target_d10(), localisation='design',
                                         handover_alias_probability=limit))
        ctrl.start(0.0)
        period = 2.0 * ctrl.width(ctrl.stage_at(3, 305.0))
        post = gaussian_posterior([(305.0, 1.0 - alias), (305.0 + period, alias)])
        # What the summary says: below 1e-3 the alias is outside the 0.999 HPD (one mode).
        est = estimate(305.0, 0.02, modes=1 if alias < 1e-3 else 2, main=1.0 - alias)
        program = ctrl.on_estimate(est, 1.0, posterior=post)
        assert ctrl.state == 'localising' and 'about the fringe' in ctrl.reason
        z = response(program, np.array([305.0, 305.0 + period])).z
        assert abs(z[0] - z[1]) > 0.3

    def test_hands_over_once_the_alias_is_gone(self):
        ctrl = LoopController(LoopConfig(target=target_d10(), localisation='design'))
        ctrl.start(0.0)
        period = 2.0 * ctrl.width(ctrl.stage_at(3, 305.0))
        post = gaussian_posterior([(305.0, 1.0), (305.0 + period, 1e-8)])
        program = ctrl.on_estimate(estimate(305.0, 0.02), 1.0, posterior=post)
        assert ctrl.state == 'tracking' and program.protocol == 'qsp'
        assert 'beyond one window' in ctrl.reason

    def test_lost_lock_relocalises_by_the_design(self):
        ctrl = tracking_controller(localisation='design')
        x = np.linspace(295.0, 315.0, 1024)
        mass = np.exp(-0.5 * ((x - 305.0) / 0.5) ** 2)
        program = ctrl.on_estimate(estimate(305.0, 2.0), 1.01, posterior=(x, mass))
        assert ctrl.state == 'localising' and 'lost lock' in ctrl.reason
        assert 'design' in ctrl.reason
        assert program.tau_s == ctrl.design.best.program.tau_s

    @pytest.mark.parametrize('posterior', [
        pytest.param((np.arange(3.0), np.arange(4.0)), id='shapes'),
        pytest.param((np.arange(3.0), np.zeros(3)), id='no-mass'),
        pytest.param((np.arange(3.0), np.array([1.0, np.nan, 1.0])), id='nan'),
        pytest.param(3.0, id='not-a-pair'),
    ])
    def test_bad_posterior(self, posterior):
        ctrl = LoopController(LoopConfig(target=target_d10()))
        ctrl.start(0.0)
        with pytest.raises(OptionError):
            ctrl.on_estimate(estimate(305.0, 1.0), 1.0, posterior=posterior)


@pytest.fixture(scope='module')
def auto_target():
    """Return the sequencer's default target: protocol auto, 1000 shots, 2.3 us overhead."""
    from nv_core.library import choose_protocol
    choice = choose_protocol(2.3e-6, 5e-8, 0.0, shots=1000, operating_temperature_k=305.0)
    return choice.program.replace(t_init_s=2e-6, t_read_s=3e-7, t_dead_s=0.0, t_dose_s=0.0)


def localise(target, truth_k, seed, localisation, lab_s=4.0):
    """Run sensor -> filter -> controller until the hand-over; return what it handed over."""
    ctrl = LoopController(LoopConfig(target=target, localisation=localisation))
    filt = TemperatureFilter(295.0, 315.0)
    clock = [0.0]
    sensor = SimulatedSensor(ConstantTrajectory(truth_k), np.random.default_rng(seed),
                             limits=BackendLimits(max_programs_per_s=10.0),
                             clock=lambda: clock[0])
    sensor.arm(ctrl.start(0.0))
    while sensor.lab_time_s < lab_s:
        batch = sensor.run()
        clock[0] = batch.lab_end_s
        filt.update(sensor.armed.program, batch.histogram, lab_time_end_s=batch.lab_end_s)
        est = filt.summary()
        new = ctrl.on_estimate(est, batch.lab_end_s, posterior=filt.masses())
        if new is not None:
            sensor.arm(new)
        if ctrl.state == 'tracking':
            low, high = ctrl.window(ctrl.program)
            second = 1.0 - est.main_mode_probability if est.modes > 1 else 0.0
            return batch.lab_end_s, second, low <= truth_k <= high, ctrl.reason
    return None, None, None, ctrl.reason


class TestLocalisationEndsRight:
    """The truths of the livelock traced in issue 19 (below 300 K, above 308 K) lock right."""

    @pytest.mark.parametrize('localisation', ['ladder', 'design'])
    @pytest.mark.parametrize('index', [pytest.param(185, id='298.34K'),
                                       pytest.param(33, id='309.43K')])
    def test_the_benchs_livelocks_lock(self, index, localisation):
        # Runs of bench/bench_localisation.py (seed 0: truth i of default_rng(0), run seed
        # i + 1) that the ladder before issue 19 never locked in 10 s (27 of 200 did not).
        from nv_core.closed_loop.simulate import simulate_loop
        truth = float(np.random.default_rng(0).uniform(295.0, 315.0, 200)[index])
        run = simulate_loop(truth, seed=index + 1, lab_s=3.0, stop_after_tracking_s=0.2,
                            loop_options={'localisation': localisation},
                            posterior=localisation == 'design')
        assert run.locked_at_s is not None and run.locked_at_s < 2.0
        assert run.alias_handovers == 0 and run.state == 'tracking'

    @pytest.mark.parametrize('localisation', ['design', 'ladder'])
    @pytest.mark.parametrize('truth_k, seed', [pytest.param(298.0, 1901, id='298K'),
                                               pytest.param(309.5, 1902, id='309.5K')])
    def test_locks_within_two_seconds_on_the_right_fringe(self, auto_target, truth_k, seed,
                                                          localisation):
        locked, second, inside, reason = localise(auto_target, truth_k, seed, localisation)
        assert locked is not None and locked < 2.0, reason
        assert inside and second <= 1e-3
        if localisation == 'design':
            assert 'beyond one window' in reason
