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
The ROS-free loop simulation: ``simulate_loop`` and ``python -m nv_core.closed_loop simulate``.

Short runs (2-3 s of lab time, 10^4 shots per batch) of the loop as the nodes run it: the JSON
contract of the command, determinism for a seed, a constant truth that is locked and tracked,
a step that is followed, the per-batch rows and the early stops the benchmarks use, and the
one-line errors of bad arguments. That the defaults are the nodes' is checked in
tests/ros/test_simulate_defaults.py (it imports the nodes).
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import nv_core
from nv_core.closed_loop import LoopConfig, STATES
from nv_core.closed_loop.simulate import (default_target, ESTIMATOR_DEFAULTS, FINAL_KEYS,
                                          LoopRun, ROW_FIELDS, RUN_KEYS, simulate_loop)
from nv_core.errors import OptionError, UnknownOptionError
from nv_core.programs import ramsey
import pytest

SOURCE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(nv_core.__file__)))
#: The project's smoke check: 305.3 K, seed 1, 2 s of lab time, 10^4 shots per batch.
SMOKE = ('--truth-k', '305.3', '--seed', '1', '--lab-s', '2', '--shots', '10000')


def run_cli(*args):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [SOURCE_ROOT] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    return subprocess.run([sys.executable, '-m', 'nv_core.closed_loop', 'simulate', *args],
                          env=env, capture_output=True, text=True, timeout=120, check=False)


def short_run(truth_k=305.3, **kwargs):
    kwargs = {'seed': 1, 'lab_s': 2.0, 'shots': 10_000, **kwargs}
    return simulate_loop(truth_k, **kwargs)


@pytest.fixture(scope='module')
def smoke():
    proc = run_cli(*SMOKE)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1
    return json.loads(lines[0])


@pytest.fixture(scope='module')
def smoke_run():
    return short_run(record=True)


# -------------------------------------------------------------------------- the command
class TestCommand:

    def test_prints_one_object_with_the_contract_keys(self, smoke):
        assert tuple(smoke) == RUN_KEYS
        assert tuple(smoke['final']) == FINAL_KEYS
        assert isinstance(smoke['locked_at_s'], float)
        assert smoke['state'] in STATES
        for key in ('batches', 'widened', 'relocalised', 'alias_handovers'):
            assert isinstance(smoke[key], int) and smoke[key] >= 0, key
        assert isinstance(smoke['final']['modes'], int)
        assert all(isinstance(smoke['final'][k], float) for k in FINAL_KEYS if k != 'modes')
        assert smoke['truth_end_k'] == 305.3

    def test_prints_what_the_library_returns(self, smoke, smoke_run):
        # The same arguments give the same run, in another process too.
        assert smoke == json.loads(json.dumps(smoke_run.to_dict()))

    def test_a_constant_truth_is_locked_and_tracked(self, smoke):
        assert 0.0 < smoke['locked_at_s'] < 2.0
        assert smoke['state'] == 'tracking'
        final = smoke['final']
        assert final['credible_low_k'] <= smoke['truth_end_k'] <= final['credible_high_k']
        assert final['modes'] == 1 and abs(final['mean_k'] - 305.3) < 0.05
        assert smoke['relocalised'] == 0 and smoke['alias_handovers'] == 0

    @pytest.mark.parametrize('args, needle', [
        pytest.param(('--truth-k', '320'), '--truth-k: 320.0 K lies outside the prior',
                     id='truth-outside-prior'),
        pytest.param((), 'required: --truth-k', id='no-truth'),
        pytest.param(('--truth-k', '305', '--lab-s', '0'), '--lab-s: expected > 0 s',
                     id='lab-zero'),
        pytest.param(('--truth-k', '305', '--shots', '0'), '--shots: expected an integer >= 1',
                     id='shots-zero'),
        pytest.param(('--truth-k', '305', '--t-ovh-s=-1e-6'), '--t-ovh-s: expected >= 0',
                     id='overhead-negative'),
        pytest.param(('--truth-k', '305', '--seed', '-1'), '--seed: expected an integer >= 0',
                     id='seed-negative'),
        pytest.param(('--truth-k', '305', '--step-at-s', '1'),
                     '--step-at-s, --step-to-k: expected both', id='step-without-value'),
        pytest.param(('--truth-k', '305', '--step-at-s', '1', '--step-to-k', '290'),
                     '--step-to-k: 290.0 K lies outside the prior', id='step-outside-prior'),
        pytest.param(('--truth-k', '305', '--colour', 'red'), 'unrecognized arguments',
                     id='unknown-option'),
    ])
    def test_rejects_bad_input_with_one_line(self, args, needle):
        proc = run_cli(*args)
        assert proc.returncode == 2
        assert proc.stdout == ''
        assert len(proc.stderr.splitlines()) == 1 and proc.stderr.startswith('error: ')
        assert needle in proc.stderr


# -------------------------------------------------------------------------- the library
class TestSimulateLoop:

    def test_a_seed_gives_the_same_run(self, smoke_run):
        again = short_run(record=True)
        assert again.to_dict() == smoke_run.to_dict()
        for name in ROW_FIELDS:
            np.testing.assert_array_equal(again.rows[name], smoke_run.rows[name])
        other = short_run(seed=2, record=True)
        assert not np.array_equal(other.rows['mean_k'], smoke_run.rows['mean_k'][:len(
            other.rows['mean_k'])])

    def test_a_generator_is_a_seed(self, smoke_run):
        run = short_run(seed=np.random.default_rng(1))
        assert run.to_dict() == smoke_run.to_dict()

    def test_a_step_during_localisation_is_followed(self):
        run = short_run(305.0, lab_s=3.0, step_at_s=0.3, step_to_k=303.0)
        assert run.truth_end_k == 303.0
        assert run.state == 'tracking' and run.locked_at_s > 0.3
        assert run.final['credible_low_k'] <= 303.0 <= run.final['credible_high_k']
        assert run.alias_handovers == 0

    def test_the_handover_holds_the_truth(self, smoke_run):
        assert len(smoke_run.handovers) == 1 + smoke_run.relocalised
        first = smoke_run.handovers[0]
        assert first.lab_time_s == smoke_run.locked_at_s and first.truth_k == 305.3
        assert first.window_low_k <= 305.3 <= first.window_high_k
        assert not first.alias and smoke_run.alias_handovers == 0

    def test_rows_hold_every_batch(self, smoke_run):
        rows = smoke_run.rows
        assert set(rows) == set(ROW_FIELDS)
        assert all(len(rows[name]) == smoke_run.batches for name in ROW_FIELDS)
        assert rows['lab_end_s'][-1] == smoke_run.lab_time_s >= 2.0
        assert np.all(np.diff(rows['lab_end_s']) > 0.0)
        assert rows['shots'].sum() == smoke_run.shots == 10_000 * smoke_run.batches
        tracking = rows['state'] == STATES.index('tracking')
        first = int(np.argmax(tracking))
        assert rows['lab_end_s'][first] == smoke_run.locked_at_s
        assert smoke_run.shots_to_lock == 10_000 * (first + 1)
        assert np.all(rows['stage'][tracking] == -1)
        # The localisation runs Ramsey stages, the tracking the auto target (QSP).
        assert set(rows['protocol'][:first + 1]) == {'ramsey'}
        assert rows['protocol'][-1] == default_target().protocol == 'qsp'
        assert rows['mean_k'][-1] == smoke_run.final['mean_k']
        assert rows['widened'].sum() == smoke_run.widened

    def test_stops_once_tracking_has_held(self):
        run = short_run(lab_s=10.0, stop_after_tracking_s=0.25)
        assert run.stopped_early and run.state == 'tracking'
        assert 0.25 <= run.lab_time_s - run.locked_at_s < 0.25 + 0.1
        assert run.lab_time_s < 2.0

    def test_the_hook_sees_every_batch_and_can_stop_the_run(self):
        seen = []

        def hook(step):
            seen.append((step.index, step.previous_state, step.controller.state,
                         step.estimate.shots_used))
            return step.index == 4

        run = short_run(on_batch=hook)
        assert run.batches == 5 and run.stopped_early
        assert [s[0] for s in seen] == list(range(5))
        assert [s[3] for s in seen] == [10_000 * k for k in range(1, 6)]

    def test_max_batches(self):
        run = short_run(max_batches=3)
        assert run.batches == 3 and run.stopped_early and run.locked_at_s is None
        assert run.state == 'localising'

    def test_options_reach_the_filter_and_the_controller(self, smoke_run):
        # The credible interval of a narrow (Gaussian) posterior: 2 x 2.576 std at 99 %,
        # 2 x 1.960 std at 95 %.
        wide = short_run(filter_options={'credible_level': 0.99})
        for run, half in ((wide, 2.576), (smoke_run, 1.960)):
            width = run.final['credible_high_k'] - run.final['credible_low_k']
            assert width / run.final['std_k'] == pytest.approx(2.0 * half, rel=0.05)
        config = LoopConfig(default_target(shots=10_000), min_retune_interval_s=0.5)
        slow = short_run(config=config, shots=None, lab_s=4.0)
        assert slow.locked_at_s > smoke_run.locked_at_s

    def test_starts_on_the_target_without_localisation(self):
        # A prior within the target's fringe window (304.93-305.07 K): tracking from the
        # first estimate on.
        run = short_run(305.0, localise=False, lab_s=0.5,
                        filter_options={'prior_low_k': 304.96, 'prior_high_k': 305.04})
        assert run.locked_at_s == pytest.approx(10_000 * default_target().cycle_time_s)
        assert run.state == 'tracking' and run.handovers == () and run.relocalised == 0
        assert run.final['credible_low_k'] <= 305.0 <= run.final['credible_high_k']

    def test_the_posterior_can_reach_the_controller(self):
        # The localisation by experiment design needs it; the node passes the estimate only.
        seen = []
        run = short_run(posterior=True, on_batch=lambda step: seen.append(step.index) and None)
        assert run.state == 'tracking' and run.locked_at_s < 2.0
        assert run.final['credible_low_k'] <= 305.3 <= run.final['credible_high_k']
        assert len(seen) == run.batches

    def test_a_target_program(self):
        target = ramsey(1e-6, 0.0, shots=5000)
        run = short_run(target=target, shots=None, lab_s=0.5, record=True)
        assert isinstance(run, LoopRun)
        assert set(run.rows['shots']) == {5000}

    def test_the_filter_defaults_are_the_estimators(self):
        assert ESTIMATOR_DEFAULTS == {'prior_low_k': 295.0, 'prior_high_k': 315.0,
                                      'grid_points': 1024, 'drift_k2_per_s': 0.0,
                                      'credible_level': 0.95, 'jump_batches': 2,
                                      'jump_scan_s': 2.0}


class TestJumpsAfterLock:
    """Steps far outside the target's window after the lock: the check blocks find them."""

    @pytest.mark.parametrize('step_to_k, seed', [
        pytest.param(309.0, 1, id='up-3.7K'), pytest.param(301.9, 6, id='down-3.4K'),
        pytest.param(306.5, 21, id='up-1.2K')])
    def test_the_loop_widens_relocalises_and_tracks_the_new_truth(self, step_to_k, seed):
        # Found within one cycle of the check stages (0, 2, 4: a block per 2.2 s), then
        # localised again and tracked.
        run = simulate_loop(305.3, seed=seed, lab_s=11.0, step_at_s=3.0, step_to_k=step_to_k,
                            record=True)
        rows = run.rows
        widened = rows['lab_end_s'][rows['widened'] > 0]
        assert run.widened == 1 and run.relocalised == 1 and widened[0] > 3.0
        assert widened[0] - 3.0 < 3 * 2.2 + 0.5
        assert run.state == 'tracking' and run.alias_handovers == 0
        final = run.final
        assert abs(final['mean_k'] - step_to_k) < 5.0 * final['std_k'] + 1e-3

    def test_without_check_blocks_the_jump_goes_unseen(self):
        # What the check blocks are for: the target alone tracks the old fringe, wrongly
        # sure (the estimate stays at +-mK near 305.3 K while the truth is 301.9 K).
        run = simulate_loop(305.3, seed=6, lab_s=8.0, step_at_s=3.0, step_to_k=301.9,
                            loop_options={'check_interval_s': 0.0})
        assert run.widened == 0 and run.state == 'tracking'
        assert abs(run.final['mean_k'] - 305.3) < 0.1 and run.final['std_k'] < 0.01


class TestSimulateLoopErrors:

    @pytest.mark.parametrize('kwargs', [
        pytest.param({'truth_k': 294.9}, id='truth-below-prior'),
        pytest.param({'truth_k': math.inf}, id='truth-infinite'),
        pytest.param({'truth_k': '305'}, id='truth-string'),
        pytest.param({'lab_s': -1.0}, id='lab-negative'),
        pytest.param({'shots': 0}, id='shots-zero'),
        pytest.param({'shots': True}, id='shots-bool'),
        pytest.param({'shots': 10.0}, id='shots-float'),
        pytest.param({'t_ovh_s': -1.0}, id='overhead-negative'),
        pytest.param({'step_at_s': 1.0}, id='step-half'),
        pytest.param({'step_at_s': 1.0, 'step_to_k': 320.0}, id='step-outside-prior'),
        pytest.param({'seed': -1}, id='seed-negative'),
        pytest.param({'seed': 1.5}, id='seed-float'),
        pytest.param({'stop_after_tracking_s': -1.0}, id='stop-negative'),
        pytest.param({'max_batches': 0}, id='max-batches-zero'),
        pytest.param({'on_batch': 3}, id='hook-not-callable'),
        pytest.param({'target': 'qsp'}, id='target-not-program'),
        pytest.param({'target': ramsey(1e-6, 0.0), 't_ovh_s': 1e-6}, id='target-and-overhead'),
        pytest.param({'config': LoopConfig(ramsey(1e-6, 0.0)), 'shots': 10},
                     id='config-and-shots'),
        pytest.param({'filter_options': {'prior_low_k': 306.0}}, id='truth-below-new-prior'),
        pytest.param({'filter_options': {'prior_low_k': 310.0, 'prior_high_k': 300.0}},
                     id='prior-reversed'),
        pytest.param({'limits': {'max_depth': 3}}, id='limits-not-limits'),
    ])
    def test_bad_argument(self, kwargs):
        kwargs = {'truth_k': 305.0, 'seed': 0, **kwargs}
        with pytest.raises(OptionError):
            simulate_loop(kwargs.pop('truth_k'), **kwargs)

    def test_unknown_filter_option(self):
        with pytest.raises(UnknownOptionError, match='grid_pionts'):
            simulate_loop(305.0, seed=0, filter_options={'grid_pionts': 64})

    def test_unknown_loop_option(self):
        with pytest.raises(UnknownOptionError, match='retune_fractoin'):
            simulate_loop(305.0, seed=0, loop_options={'retune_fractoin': 0.1})
