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
The suite across hosts of one DDS domain: three network namespaces on a bridge (netns.py).

Two "set-up" hosts each run a sensor's sequencer and simulated backend (``nv-suite --roles
sequencer,sim_backend``, namespaces nv0 and nv1, different true temperatures), an "analysis"
host both estimators and recorders (``--roles estimator,recorder``); every node runs inside its
host's namespace, discovery by multicast on the test subnet only, data over UDP (no shared
memory past the links). The stacks converge as on one host: each recording holds every batch
from ``batch_seq`` 0, and the last estimate of each sensor holds its own truth; the bytes each
host's interface sent and received cover the counts its sensor recorded (the data crossed the
links). Faults: a set-up host's link down for 2 s and back (its estimator reports the silence,
every batch published before the fault is recorded, a gap, if any, is counted by the replay,
the batches come back and the estimate holds the truth); a set-up host killed (every process,
SIGKILL) and started again (its estimator reports the silence, the new backend is recorded
from ``batch_seq`` 0 and the estimate converges again). Skipped, with the reason, where
namespaces cannot be made (not root).
"""

import json
import os
import re
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader
from netns import HostNet, NetnsUnavailable
from nv_recording import bag
import pytest
from suite_run import nv_suite_path

#: A heavy multi-process run (three hosts, six nodes, two recorders): alone, after the rest.
pytestmark = pytest.mark.serial

#: Wall seconds the set-up hosts run (nv-suite --duration: from their start).
RUN_S = 20.0
#: The true temperature of each sensor [K].
TRUE_K = {'nv0': 304.2, 'nv1': 306.1}
TIMEOUT_S = 60.0
#: The phases of the fault test [s], the outage of its link [s], the estimator's silence [s].
PHASE_S = 5.0
OUTAGE_S = 2.0
SILENCE_S = 1.0


class HostSuite:
    """``nv-suite`` in one host of the test bed, its output in a log file."""

    def __init__(self, net, host, tmp_path, env, *args):
        self.log_path = tmp_path / f'{host}.log'
        self._log = open(self.log_path, 'wb')
        self.popen = subprocess.Popen(net.argv(host, [str(nv_suite_path()), *args]),
                                      env=net.env(env), stdin=subprocess.DEVNULL,
                                      stdout=self._log, stderr=subprocess.STDOUT)

    def log(self):
        return self.log_path.read_text(encoding='utf-8', errors='replace')

    def wait_for_log(self, pattern, timeout=TIMEOUT_S):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if re.search(pattern, self.log(), re.MULTILINE):
                return
            if self.popen.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f'{pattern!r} not in the output after {timeout} s:\n{self.log()}')

    def wait(self, timeout=TIMEOUT_S):
        try:
            return self.popen.wait(timeout=timeout)
        finally:
            self._log.close()

    def stop(self):
        self.popen.send_signal(signal.SIGINT)
        return self.wait()


@pytest.fixture
def three_hosts():
    try:
        net = HostNet(['setup1', 'setup2', 'analysis'])
    except NetnsUnavailable as error:
        pytest.skip(str(error))
    with net:
        yield net


def _recorded(bag_dir):
    """Return {topic: [(decoded message, CDR size)]} of a bag."""
    from mcap_ros2.decoder import DecoderFactory
    out = {}
    for path in bag.mcap_paths(bag_dir):
        with open(path, 'rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages():
                out.setdefault(channel.topic, []).append((decoded, len(message.data)))
    return out


def test_two_setups_and_an_analysis_host_converge_as_on_one_host(three_hosts, ros_domain,
                                                                 tmp_path):
    net = three_hosts
    record = tmp_path / 'rec'
    common = ('--record', str(record), '--discovery-range', 'SUBNET')
    analysis = HostSuite(net, 'analysis', tmp_path, ros_domain.env, '--namespace', 'nv0',
                         '--namespace', 'nv1', '--roles', 'estimator,recorder', *common)
    analysis.wait_for_log(r'^\[supervisor\] started nv1/estimator')
    setups = [HostSuite(net, f'setup{k + 1}', tmp_path, ros_domain.env, '--namespace', ns,
                        '--roles', 'sequencer,sim_backend', '--duration', str(RUN_S),
                        '--param', f'sim_backend:true_temperature_k={TRUE_K[ns]}', *common)
              for k, ns in enumerate(TRUE_K)]
    for setup in setups:          # the start gate opens once the other host's recorder records
        setup.wait_for_log(r'start gate open')
    for setup in setups:          # each stops itself after RUN_S
        assert setup.wait(timeout=RUN_S + TIMEOUT_S) == 0, setup.log()
    assert analysis.stop() == 0, analysis.log()
    counters = {host: net.counters(host) for host in net.hosts}

    sent = {}
    for k, ns in enumerate(TRUE_K):
        topics = _recorded(record / ns)
        counts = [m for m, _ in topics[f'/{ns}/counts']]
        # Every batch from 0, of one backend, in order: nothing lost across the link.
        assert len({m.backend_instance_id for m in counts}) == 1
        assert [m.batch_seq for m in counts] == list(range(len(counts)))
        assert len(counts) > 500, len(counts)
        # Converged on this sensor's own truth.
        last = topics[f'/{ns}/estimate'][-1][0]
        assert _holds(last, TRUE_K[ns]), (ns, last)
        sent[f'setup{k + 1}'] = sum(size for _, size in topics[f'/{ns}/counts'])
    # The counts crossed the links: each set-up host sent at least their bytes, the analysis
    # host received at least both.
    for host, size in sent.items():
        assert counters[host]['tx_bytes'] > size, (host, counters[host], size)
    assert counters['analysis']['rx_bytes'] > sum(sent.values()), counters


def _holds(estimate, truth):
    """
    Whether an estimate's outer credible interval (probability 0.999) holds the truth.

    The test asks whether the stacks converged on their own sensor, not whether the posterior is
    calibrated (tests/nv_core/test_inference.py measures its coverage over many runs). The 0.95
    interval misses a calibrated truth once in 20: four checks per CI run fail up to 19 % of the
    runs (seen: 304.2 K just outside [.., 304.1999 K]). The 0.999 interval: four checks fail at
    most 0.4 % of the runs; a stack converged on the other sensor (1.9 K away, intervals of a
    few mK) still fails every time.
    """
    return estimate.outer_low_k <= truth <= estimate.outer_high_k


def _runs(counts):
    """Return [(backend_instance_id, [(batch_seq, publish stamp [s])])] in recorded order."""
    runs = []
    for m in counts:
        if not runs or runs[-1][0] != m.backend_instance_id:
            runs.append((m.backend_instance_id, []))
        runs[-1][1].append((m.batch_seq, m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec))
    return runs


def _silences(topics, ns):
    """Return the publish stamps [s] of nv_estimator's diagnostics saying 'backend silent'."""
    return [d.header.stamp.sec + 1e-9 * d.header.stamp.nanosec
            for d, _ in topics['/diagnostics'] if d.status[0].name == f'/{ns}/nv_estimator'
            and 'backend silent' in d.status[0].message]


def _lost_batches(bag_dir):
    done = subprocess.run([sys.executable, '-m', 'nv_recording.replay', 'estimate', '--quiet',
                           str(bag_dir)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)['lost_batches']


def test_a_link_down_and_a_host_restarted_are_reported_and_recovered(
        three_hosts, ros_domain, tmp_path):
    # setup1's link goes down for OUTAGE_S and comes back; then setup2 is killed (every process
    # of the host, SIGKILL) and its stack started again, as at a reboot.
    net = three_hosts
    record = tmp_path / 'rec'
    common = ('--record', str(record), '--discovery-range', 'SUBNET')
    analysis = HostSuite(net, 'analysis', tmp_path, ros_domain.env, '--namespace', 'nv0',
                         '--namespace', 'nv1', '--roles', 'estimator,recorder', '--param',
                         f'estimator:silence_timeout_s={SILENCE_S}', *common)
    analysis.wait_for_log(r'^\[supervisor\] started nv1/estimator')

    def setup(host, ns, logs):
        return HostSuite(net, host, logs, ros_domain.env, '--namespace', ns, '--roles',
                         'sequencer,sim_backend', '--param',
                         f'sim_backend:true_temperature_k={TRUE_K[ns]}', *common)

    first = {'nv0': setup('setup1', 'nv0', tmp_path), 'nv1': setup('setup2', 'nv1', tmp_path)}
    for suite in first.values():
        suite.wait_for_log(r'start gate open')
    time.sleep(PHASE_S)                  # the experiment's phases (nothing is waited for)
    t_down = time.time()
    net.link('setup1', False)
    time.sleep(OUTAGE_S)                 # the outage itself
    net.link('setup1', True)
    t_up = time.time()
    time.sleep(PHASE_S)
    t_kill = time.time()
    for pid in net.pids('setup2'):
        os.kill(pid, signal.SIGKILL)
    first['nv1'].wait()
    (tmp_path / 'rebooted').mkdir()
    again = setup('setup2', 'nv1', tmp_path / 'rebooted')
    again.wait_for_log(r'start gate open')
    time.sleep(PHASE_S)
    assert first['nv0'].stop() == 0, first['nv0'].log()
    assert again.stop() == 0, again.log()
    assert analysis.stop() == 0, analysis.log()

    # The link down: reported, nothing published before it lost, the gap marked, recovered.
    topics = _recorded(record / 'nv0')
    ((_, seqs),) = _runs([m for m, _ in topics['/nv0/counts']])
    before = [q for q, stamp in seqs if stamp < t_down]
    assert before == list(range(len(before))) and len(before) > 100
    recorded = [q for q, _ in seqs]
    missing = sorted(set(range(recorded[-1] + 1)) - set(recorded))
    assert not missing or missing[0] > before[-1]
    assert _lost_batches(record / 'nv0') == len(missing)
    assert any(stamp > t_up + 1.0 for _, stamp in seqs)     # the batches came back
    assert any(t_down < stamp < t_up + SILENCE_S + 1.5 for stamp in _silences(topics, 'nv0'))
    last = topics['/nv0/estimate'][-1][0]
    assert _holds(last, TRUE_K['nv0']), last

    # The host killed and started again: reported, picked up again as a new backend.
    topics = _recorded(record / 'nv1')
    runs = _runs([m for m, _ in topics['/nv1/counts']])
    assert len(runs) == 2 and runs[0][0] != runs[1][0]
    for _, seqs in runs:
        assert [q for q, _ in seqs] == list(range(len(seqs))) and len(seqs) > 100
    assert all(stamp < t_kill + 0.5 for _, stamp in runs[0][1])    # killed: ends at the kill
    assert any(t_kill < stamp for stamp in _silences(topics, 'nv1'))
    last = topics['/nv1/estimate'][-1][0]
    assert _holds(last, TRUE_K['nv1']), last
