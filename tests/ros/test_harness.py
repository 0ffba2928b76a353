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

"""The test harness itself: domain leases, escalation to SIGKILL, shared-memory clean-up."""

import os
from pathlib import Path
import re
import signal
import sys

import pytest

STUBBORN = """
import signal, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
print('ready', flush=True)
while True:
    time.sleep(1)
"""


def _zombies_cleaned(report):
    match = re.search(r'(\d+) zombie segments cleaned', report)
    assert match, report
    return int(match.group(1))


def test_domain_lease_is_exclusive(ros_domain, ros_domain_factory):
    others = [ros_domain_factory() for _ in range(5)]
    ids = [ros_domain.domain_id] + [d.domain_id for d in others]
    assert len(set(ids)) == len(ids)
    assert ros_domain.env['ROS_DOMAIN_ID'] == str(ros_domain.domain_id)
    assert ros_domain.env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_LOCALHOST_ONLY' not in ros_domain.env
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


def test_sigint_then_sigkill_after_the_grace_period(ros_processes, tmp_path):
    script = tmp_path / 'stubborn.py'
    script.write_text(STUBBORN)
    process = ros_processes.start_python(script, name='stubborn')
    process.wait_for_log('ready')
    assert process.stop(signal.SIGINT, grace=0.5) == -signal.SIGKILL
    assert process.killed


def test_shared_memory_of_a_killed_node_is_cleaned(ros_processes, ros_clean_shared_memory):
    node = ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'period_s:=0.1')
    node.wait_for_log('published ')
    assert node.stop(signal.SIGKILL) == -signal.SIGKILL
    ros_processes.stop_all()
    # stop_all cleaned up after the killed node: nothing of it is left for a second clean.
    if not (Path(sys.executable).parent / 'fastdds').exists():
        pytest.skip('fastdds tool not installed')
    assert _zombies_cleaned(ros_clean_shared_memory()) == 0


FAILING_TEST = """
def test_fails_with_a_running_node(ros_processes):
    node = ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'period_s:=0.1')
    node.wait_for_log('published ')
    assert False, 'deliberate failure'
"""


def test_logs_of_the_nodes_are_attached_to_a_failure(pytester):
    pytester.makeconftest(Path(__file__).with_name('conftest.py').read_text(encoding='utf-8'))
    pytester.makepyfile(test_deliberate=FAILING_TEST)
    result = pytester.runpytest_subprocess('-p', 'no:cacheprovider', '-p', 'no:xdist')
    result.assert_outcomes(failed=1)
    output = result.stdout.str()
    assert 'log of nv_sequencer/nv-sequencer' in output
    assert 'sequencer started' in output
    assert 'deliberate failure' in output
