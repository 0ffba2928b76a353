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
``nv_bridge.streams``: the stream rules the estimator node and the replay share, ROS-free.

(That the node uses these very definitions is checked where rclpy is:
``tests/ros/test_estimator_streams.py``.)
"""

import math
import os
import subprocess
import sys

from nv_bridge import streams
from nv_core.errors import FieldError
from nv_core.inference import TemperatureFilter
from nv_recording import replay
import pytest


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))


class TestStreamTracker:

    def test_consecutive_batches_gaps_and_restarts(self):
        tracker = streams.StreamTracker()
        kinds = [tracker.see(instance, seq) for instance, seq in [
            ('a', 0), ('a', 1), ('a', 4), ('a', 5), ('b', 0), ('b', 2), ('a', 9)]]
        assert kinds == ['first', 'next', 'gap', 'next', 'restart', 'gap', 'restart']
        assert (tracker.gaps, tracker.lost_batches, tracker.restarts) == (2, 3, 2)

    def test_a_first_batch_with_a_later_seq_is_not_a_gap(self):
        tracker = streams.StreamTracker()
        assert tracker.see('a', 7) == 'first'
        assert (tracker.gaps, tracker.lost_batches) == (0, 0)


class TestStreamTrackerErrors:

    @pytest.mark.parametrize('seq', [pytest.param(1, id='repeated'),
                                     pytest.param(0, id='backwards')])
    def test_a_batch_not_after_the_previous_is_rejected_and_changes_nothing(self, seq):
        tracker = streams.StreamTracker()
        tracker.see('a', 0)
        tracker.see('a', 1)
        with pytest.raises(streams.BatchRejected, match='not after the previous') as info:
            tracker.see('a', seq)
        assert info.value.field == 'batch_seq'
        assert tracker.see('a', 2) == 'next'


class TestLabSpanAndSchedule:

    def test_lab_span(self):
        assert streams.lab_span(1.0, 1.5) == 0.5
        assert streams.lab_span(2.0, 2.0) == 0.0

    @pytest.mark.parametrize('start, end', [
        pytest.param(1.0, 0.5, id='backwards'), pytest.param(math.nan, 1.0, id='nan'),
        pytest.param(0.0, math.inf, id='inf')])
    def test_a_bad_span_is_rejected(self, start, end):
        with pytest.raises(streams.BatchRejected) as info:
            streams.lab_span(start, end)
        assert info.value.field == 'lab_time_end_s'

    @pytest.mark.parametrize('end, period, last_published, last_end, due', [
        pytest.param(1.0, 0.5, None, None, True, id='first'),
        pytest.param(1.0, 0.0, 0.99, 0.99, True, id='every-batch'),
        pytest.param(1.2, 0.5, 1.0, 1.1, False, id='too-soon'),
        pytest.param(1.5, 0.5, 1.0, 1.4, True, id='period-reached'),
        pytest.param(0.1, 0.5, 1.0, 1.4, True, id='clock-went-back'),
    ])
    def test_publication_due(self, end, period, last_published, last_end, due):
        assert streams.publication_due(end, period, last_published, last_end) is due

    @pytest.mark.parametrize('end, period, last, last_end, changed, due', [
        pytest.param(1.0, 0.1, None, None, False, True, id='first'),
        pytest.param(1.05, 0.1, 1.0, 1.04, False, False, id='too-soon'),
        pytest.param(1.05, 0.1, 1.0, 1.04, True, True, id='new-program'),
        pytest.param(1.1, 0.1, 1.0, 1.09, False, True, id='period-reached'),
        pytest.param(1.01, 0.0, 1.0, 1.0, False, True, id='with-every-estimate'),
        pytest.param(0.1, 0.1, 1.0, 1.09, False, True, id='clock-went-back'),
    ])
    def test_fisher_due(self, end, period, last, last_end, changed, due):
        assert streams.fisher_due(end, period, last, last_end, changed) is due


class TestSettings:

    def test_defaults_are_the_settings_defaults_and_build_a_filter(self):
        assert streams.FILTER_DEFAULTS == {
            name: s.default for name, s in streams.ESTIMATOR_SETTINGS.items()}
        assert set(streams.FILTER_PARAMETERS) == set(streams.FILTER_DEFAULTS) - {
            'publish_period_s', 'fisher_period_s'}
        filt = streams.build_filter(streams.FILTER_DEFAULTS)
        assert isinstance(filt, TemperatureFilter)
        streams.check_settings(streams.FILTER_DEFAULTS)

    def test_the_replay_uses_the_shared_defaults(self):
        settings, sources = replay.resolve_settings({}, {})
        assert settings == streams.FILTER_DEFAULTS
        assert set(sources.values()) == {'default'}
        assert replay.FILTER_DEFAULTS is streams.FILTER_DEFAULTS

    def test_importing_streams_needs_no_ros(self):
        code = ('import sys; import nv_bridge.streams; '
                "print(sorted(m for m in sys.modules if m.split('.')[0] in "
                "('rclpy', 'nv_msgs_py', 'nv_bridge')))")
        proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                              timeout=60, env=_env())
        assert proc.returncode == 0, proc.stderr
        # Nothing of ROS, and nothing of the bridge but the package and the module itself.
        assert proc.stdout.strip() == "['nv_bridge', 'nv_bridge.streams']"


class TestSettingsErrors:

    @pytest.mark.parametrize('name, value', [
        pytest.param('grid_points', 63, id='grid-too-small'),
        pytest.param('credible_level', 1.0, id='credible-too-high'),
        pytest.param('drift_k2_per_s', -1.0, id='negative-drift'),
    ])
    def test_a_value_out_of_bounds_names_the_setting(self, name, value):
        with pytest.raises(FieldError) as info:
            streams.check_settings({**streams.FILTER_DEFAULTS, name: value})
        assert info.value.field == name

    def test_the_prior_must_be_ordered(self):
        with pytest.raises(FieldError, match='prior_low_k < prior_high_k') as info:
            streams.check_settings({**streams.FILTER_DEFAULTS, 'prior_low_k': 320.0})
        assert info.value.field == 'prior_low_k'
