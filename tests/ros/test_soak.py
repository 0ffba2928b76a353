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
Soak: one hour of lab time of the whole suite, with real processes, at a high ``time_scale``.

The four nodes of one sensor (recorder, backend, estimator, closed-loop sequencer with the
default ``auto`` target, d = 3 QSP, at ``SHOTS`` shots per batch) run until the estimates
are stamped one hour of lab time after the start. Meanwhile the resident memory (``VmRSS`` of
``/proc/<pid>/status``) of each node is sampled every ``SAMPLE_PERIOD_S`` of wall time.

The soak is the steady state: the estimator's prior is the target's fringe around its working
point and the sequencer starts tracking (``localise:=false``). The localisation is a
transient that other tests cover (``test_closed_loop.py``, ``test_faults.py``), and while the
posterior is wide the estimator sustains only ~10 batches/s (each new 0.05 K of its mean costs
the Fisher diagnostics' Ramsey reference ~60-100 ms), below this soak's ~40 batches/s.

What it shows:

- no batch is dropped: the bag holds every batch from ``batch_seq`` 0 on without a hole, and
  one estimate per batch (the estimator publishes at every batch), stamped with the lab end
  of each batch in order; the estimator reports no gap and nothing rejected; the recorder no
  DDS message lost;
- each node's memory is flat: after a warm-up (the first ``WARMUP_FRACTION`` of the lab
  hour) the least-squares slope of its RSS against lab time is below
  ``MAX_SLOPE_MB_PER_LAB_HOUR`` (3 MB per lab hour) and its largest RSS in the last quarter
  of the run exceeds the median of the first quarter after the warm-up by less than
  ``MAX_GROWTH_MB`` (3 MB). The hour has ~3900 batches (6 messages each through the
  recorder): a leak of ~1 kB per batch in any node (~150 bytes per message in the recorder)
  would fail; measured: below 0.5 MB per lab hour and 0.3 MB for every node;
- the loop stays locked: the last estimate's credible interval holds the true temperature.

It is marked ``soak`` (``-m 'not soak'`` leaves it out). It takes ~95 s of wall time for the
hour (~105 s with the start and the checks, on this 2-core machine), within the test budget,
so the default selection runs it.
"""

import collections
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
from nv_bridge.qos import RESULTS_QOS
from nv_msgs_py.msg import TemperatureEstimate
from nv_recording import bag
import pytest

#: Heavy multi-process runs: alone, after the parallel part (scripts/run_tests.sh).
pytestmark = pytest.mark.serial

#: The sample's constant true temperature [K].
TRUE_K = 305.02
#: The estimator's prior [K]: inside the d = 3 target's fringe around 305 K (304.93-305.07 K).
PRIOR_K = (304.95, 305.06)
#: Shots per batch: ~0.94 s of lab time of the d = 3 target (cycle 4.7 us).
SHOTS = 200_000
#: Lab seconds per wall second: ~40 batches/s, an hour of lab time in ~90 s of wall time.
TIME_SCALE = 40.0
LAB_HOUR_S = 3600.0
#: Wall seconds between two samples of each node's RSS.
SAMPLE_PERIOD_S = 0.5
#: Share of the lab hour before the memory is judged (imports, caches, DDS buffers warm up).
WARMUP_FRACTION = 0.25
#: Bounds on each node's memory after the warm-up.
MAX_SLOPE_MB_PER_LAB_HOUR = 3.0
MAX_GROWTH_MB = 3.0
NODES = ('recorder', 'backend', 'estimator', 'sequencer')


def rss_mb(pid: int) -> float:
    """Resident set size of process ``pid`` [MB] (``VmRSS`` of ``/proc/<pid>/status``)."""
    with open(f'/proc/{pid}/status', encoding='ascii') as status:
        for line in status:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    raise AssertionError(f'no VmRSS in /proc/{pid}/status')


def _lab_s(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


class MemorySampler:
    """RSS of each node against the lab time of the last estimate, every ``period_s``."""

    def __init__(self, processes, estimates, period_s: float) -> None:
        self.processes, self.estimates, self.period_s = processes, estimates, period_s
        self.samples = collections.defaultdict(list)      # name -> [(lab_s, rss_mb)]
        self._next = 0.0

    def __call__(self) -> None:
        now = time.monotonic()
        if now < self._next or not self.estimates.messages:
            return
        self._next = now + self.period_s
        lab = _lab_s(self.estimates.messages[-1])
        for name, process in self.processes.items():
            self.samples[name].append((lab, rss_mb(process.popen.pid)))

    def judge(self, name: str, start_lab_s: float, end_lab_s: float):
        """Return (slope [MB / lab hour], growth [MB], samples) after the warm-up."""
        points = np.array([p for p in self.samples[name] if p[0] >= start_lab_s])
        lab, rss = points[:, 0], points[:, 1]
        slope = np.polyfit(lab / LAB_HOUR_S, rss, 1)[0]
        quarter = (end_lab_s - start_lab_s) / 4.0
        first = np.median(rss[lab < start_lab_s + quarter])
        last = np.max(rss[lab >= end_lab_s - quarter])
        return float(slope), float(last - first), len(points)


def _values(diagnostics, node):
    for array in reversed(diagnostics.messages):
        if array.status and array.status[0].name == node:
            return {kv.key: kv.value for kv in array.status[0].values}
    return {}


@pytest.mark.soak
def test_an_hour_of_lab_time_drops_no_batch_and_keeps_memory_flat(ros_processes, ros_probe,
                                                                  tmp_path):
    estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics', 100)
    bag_dir = tmp_path / 'soak'
    nodes = {
        'recorder': ros_processes.start('nv_recording', 'nv-recorder', '-p', f'output:={bag_dir}',
                                        '-p', 'discovery_period_s:=0.1'),
        'backend': ros_processes.start('nv_sim_backend', 'nv-sim-backend',
                                       '-p', f'time_scale:={TIME_SCALE}', '-p', 'seed:=21',
                                       '-p', f'true_temperature_k:={TRUE_K}'),
        'estimator': ros_processes.start('nv_estimator', 'nv-estimator',
                                         '-p', f'prior_low_k:={PRIOR_K[0]}',
                                         '-p', f'prior_high_k:={PRIOR_K[1]}'),
    }
    for topic in ('/nv/counts', '/nv/sim/true_temperature', '/nv/program_status',
                  '/nv/estimate', '/nv/fisher', '/nv/temperature'):
        ros_probe.spin_until(lambda: f'matched {topic} ' in nodes['recorder'].log(),
                             what=f'the recorder matching {topic}')
    ros_probe.spin_until(lambda: ros_probe.node.count_subscribers('/nv/counts') >= 2,
                         what='the estimator and the recorder on /nv/counts')
    nodes['sequencer'] = ros_processes.start('nv_sequencer', 'nv-sequencer',
                                             '-p', f'shots:={SHOTS}', '-p', 'localise:=false')
    sampler = MemorySampler(nodes, estimates, SAMPLE_PERIOD_S)
    wall_start = time.monotonic()

    def an_hour():
        sampler()
        return bool(estimates.messages) and _lab_s(estimates.messages[-1]) >= LAB_HOUR_S

    ros_probe.spin_until(an_hour, timeout=4.0 * LAB_HOUR_S / TIME_SCALE + 60.0,
                         what='an hour of lab time')
    wall_s = time.monotonic() - wall_start
    end_lab_s = _lab_s(estimates.messages[-1])
    last = estimates.messages[-1]
    assert last.credible_low_k <= TRUE_K <= last.credible_high_k, last

    # Stop the backend; the estimator and the recorder drain their queues: two estimator
    # diagnostics (1 s apart) count the same batches, and the recorder has as many batches
    # and estimates.
    assert nodes['backend'].stop(signal.SIGINT) == 0
    mark = len(diagnostics)

    def drained():
        used = [kv.value for array in diagnostics.messages[mark:]
                for kv in array.status[0].values
                if array.status[0].name == '/nv/nv_estimator' and kv.key == 'batches']
        recorded = _values(diagnostics, '/nv/nv_recorder')
        return (len(used) >= 2 and used[-1] == used[-2]
                and recorded.get('count /nv/counts') == used[-1]
                and recorded.get('count /nv/estimate') == used[-1])

    ros_probe.spin_until(drained, timeout=30.0,
                         what='the estimator and the recorder to drain')
    health = _values(diagnostics, '/nv/nv_estimator')
    assert (health['gaps'], health['lost_batches'], health['rejected'],
            health['restarts']) == ('0', '0', '0', '0'), health
    assert _values(diagnostics, '/nv/nv_recorder')['lost'] == '0'
    for name in ('estimator', 'sequencer', 'recorder'):
        assert nodes[name].stop(signal.SIGINT) == 0, name

    # The bag: every batch, and an estimate for each, in order.
    seqs, ends, stamps = [], [], []
    for path in bag.mcap_paths(bag_dir):
        with open(path, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages(
                    topics=['/nv/counts', '/nv/estimate'], log_time_order=False):
                if channel.topic == '/nv/counts':
                    seqs.append(msg.batch_seq)
                    ends.append(round(msg.lab_time_end_s * 1e9))
                else:
                    stamps.append(msg.header.stamp.sec * 1_000_000_000
                                  + msg.header.stamp.nanosec)
    assert seqs == list(range(len(seqs)))
    assert len(seqs) == int(health['batches'])
    assert stamps == ends
    assert ends[-1] >= LAB_HOUR_S * 1e9

    # Memory: flat after the warm-up, for every node.
    warm = WARMUP_FRACTION * LAB_HOUR_S
    report = {name: sampler.judge(name, warm, end_lab_s) for name in NODES}
    print(f'soak: {len(seqs)} batches, {end_lab_s:.0f} s of lab time in {wall_s:.1f} s of '
          f'wall time; (slope MB/lab h, growth MB, samples): {report}')
    for name, (slope, growth, samples) in report.items():
        assert samples >= 20, (name, samples)
        assert slope < MAX_SLOPE_MB_PER_LAB_HOUR, (name, report)
        assert growth < MAX_GROWTH_MB, (name, report)
