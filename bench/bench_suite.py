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
(s) The suite's cost per batch: the four nodes of k sensors as real processes, CPU from /proc.

``nv-suite --sensors K`` (the launch file's nodes and ``nv_suite.yaml``: closed loop, 1000
shots, recording on) on its own ``ROS_DOMAIN_ID`` (``NV_BENCH_DOMAIN``, 128) with localhost
discovery, for each case of ``CASES`` (``--cases``): real time (``time_scale`` 1) or as fast
as the backend goes (``time_scale`` 0), 1000 or 10^4 shots a batch, k = 1, 2, 4 (8 with
``--cases``) sensors. After the start gate opened and ``WARMUP_S`` of batches, a window of
``WINDOW_S``: each node's CPU seconds (``/proc/<pid>/stat``, utime + stime) over the window,
divided by the batches its sensor produced in it; after the stop, from each bag: the batches
produced in the window (the ``batch_seq`` range of the ``counts`` published in it, by their
publish time), the estimates' latency (the recorder's reception of an estimate minus the
publication of the batch it ends, matched by lab-time stamp: p50, p99), the batches in the bag
against the backend's last ``batch_seq``. The probe in this process takes only the estimates
(to see the suite start): with ``--probe-counts`` it also takes every ``counts`` batch, a fourth
reader beside the estimator, the recorder and the sequencer, as this bench did before
2026-12-21 20:00 (each reader costs the backend one more shared-memory push per batch). The
suite's CPU per batch is the sum over its four nodes (its processes: by default the sequencer,
backend and estimator are one container, ``nv-suite --compose``; ``--suite-arg=--no-compose``
for a process per node). The window's Fisher diagnostics give each estimator's efficiency
(the Cramér-Rao variance over the posterior's, median). The floor of rclpy's per-message cost
is measured beside it: an empty publisher / subscriber pair (``std_msgs/Empty`` at the
suite's batch rate, two processes), in the nodes' executor (rclpy's events executor) and in
rclpy's single-threaded executor. Needs ``source scripts/env.sh``; not in ``run_all.py``.
Results go to ``bench/results/bench_suite.json``.
"""

import _common
from _ros import cpu_seconds

import argparse  # noqa: I100, I202
import collections
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import time

from mcap.reader import make_reader
from nv_bridge.qos import COUNTS_QOS, RESULTS_QOS
from nv_msgs_py.msg import FisherDiagnostics, PhotonCounts, TemperatureEstimate
from nv_recording import bag
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message

DOMAIN_ID = os.environ.get('NV_BENCH_DOMAIN', '128')
WARMUP_S = 5.0
WINDOW_S = 20.0
#: (label, sensors, time_scale, shots)
CASES = {
    'rt-1000-k1': (1, 1.0, 1000), 'fast-1000-k1': (1, 0.0, 1000),
    'rt-10000-k1': (1, 1.0, 10000), 'rt-1000-k2': (2, 1.0, 1000),
    'rt-1000-k4': (4, 1.0, 1000), 'rt-1000-k8': (8, 1.0, 1000),
}
DEFAULT_CASES = ('rt-1000-k1', 'fast-1000-k1', 'rt-10000-k1', 'rt-1000-k2', 'rt-1000-k4')
#: The floor's publisher and subscriber (std_msgs/Empty at RATE messages per second), in the
#: executor named by the third argument (the suite's make_executor: events, single_threaded).
FLOOR = r"""
import sys, time
import rclpy
from nv_bridge.node_runtime import make_executor
from std_msgs.msg import Empty
rclpy.init()
node = rclpy.create_node('nv_bench_floor_' + sys.argv[1])
if sys.argv[1] == 'pub':
    pub = node.create_publisher(Empty, '/nv_bench_floor', 100)
    node.create_timer(1.0 / float(sys.argv[2]), lambda: pub.publish(Empty()))
else:
    node.create_subscription(Empty, '/nv_bench_floor', lambda m: None, 100)
executor = make_executor(sys.argv[3])
executor.add_node(node)
try:
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
"""


class Probe:
    """Sees the estimates of every namespace (and, with ``counts``, every batch)."""

    def __init__(self, namespaces, counts=False):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('nv_bench_suite_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.estimates = collections.Counter()
        self.batches = collections.Counter()
        for ns in namespaces:
            self.node.create_subscription(
                TemperatureEstimate, f'/{ns}/estimate',
                lambda m, ns=ns: self.estimates.update([ns]), RESULTS_QOS)
            if counts:
                self.node.create_subscription(
                    PhotonCounts, f'/{ns}/counts', lambda m, ns=ns: self.batches.update([ns]),
                    COUNTS_QOS)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _quantile(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))] if values else None


def bag_timeline(bag_dir):
    """
    Read a finished bag's batches and estimates.

    Returns ``(batches, estimates, efficiencies)``: ``batches`` a list of ``(publish_time_ns,
    batch_seq, lab_time_end_ns)`` of every ``counts`` message, ``estimates`` a dict ``lab-time
    stamp ns -> log_time_ns`` (the recorder's reception) of every estimate, ``efficiencies``
    ``(publish_time_ns, efficiency)`` of every ``fisher`` message (the Cramér-Rao variance over
    the posterior's).
    """
    batches, estimates, efficiencies = [], {}, []
    for path in bag.mcap_paths(bag_dir):
        with open(path, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages():
                if channel.topic.endswith('/counts'):
                    msg = deserialize_message(message.data, PhotonCounts)
                    batches.append((message.publish_time, msg.batch_seq,
                                    int(round(msg.lab_time_end_s * 1e9))))
                elif channel.topic.endswith('/estimate'):
                    msg = deserialize_message(message.data, TemperatureEstimate)
                    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                    estimates[stamp] = message.log_time
                elif channel.topic.endswith('/fisher'):
                    msg = deserialize_message(message.data, FisherDiagnostics)
                    efficiencies.append((message.publish_time, msg.efficiency))
    return batches, estimates, efficiencies


def window_figures(bag_dir, start_ns, end_ns):
    """
    Return the figures of the window ``[start_ns, end_ns)`` of a finished bag.

    ``(batches produced, latencies [s], batches recorded, published, the efficiencies of the
    window's Fisher diagnostics)``.

    Batches produced: the ``batch_seq`` range of the window (first seq published at or after
    ``start_ns`` to the first at or after ``end_ns``), so that batches the bag lost count.
    Latencies: of each estimate of a batch published in the window, its reception by the
    recorder minus the batch's publication.
    """
    batches, estimates, fisher = bag_timeline(bag_dir)
    batches.sort()
    seqs = [seq for published, seq, _ in batches if published >= start_ns]
    after = [seq for published, seq, _ in batches if published >= end_ns]
    produced = (after[0] if after else (seqs[-1] + 1 if seqs else 0)) - (seqs[0] if seqs else 0)
    latencies = [(estimates[stamp] - published) * 1e-9 for published, _, stamp in batches
                 if start_ns <= published < end_ns and stamp in estimates]
    last = max((seq for _, seq, _ in batches), default=-1)
    efficiencies = [value for published, value in fisher if start_ns <= published < end_ns]
    return produced, latencies, len(batches), last + 1, efficiencies


def run_case(label, workdir, probe_counts=False, extra=()):
    """Run one case; return its record."""
    sensors, time_scale, shots = CASES[label]
    namespaces = [f'nv{i}' for i in range(sensors)]
    record_dir = Path(workdir) / label
    log_path = Path(workdir) / f'{label}.log'
    probe = Probe(namespaces, counts=probe_counts)
    with open(log_path, 'w') as log:
        suite = subprocess.Popen(
            [sys.executable, '-m', 'nv_bringup.supervisor', '--sensors', str(sensors),
             '--record', str(record_dir), '--param', f'sim_backend:time_scale={time_scale}',
             '--param', f'sequencer:shots={shots}', *extra], stdout=log,
            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120.0
        while (len(probe.estimates) < sensors
               or log_path.read_text().count('start gate open') < sensors):
            if time.monotonic() > deadline or suite.poll() is not None:
                raise RuntimeError(f'{label}: the suite did not start:\n{log_path.read_text()}')
            probe.spin_for(0.1)
        probe.spin_for(WARMUP_S)
        pids = {name: int(pid) for name, pid in re.findall(
            r'^\[supervisor\] started (\S+) \(pid (\d+)\)', log_path.read_text(), re.MULTILINE)}
        cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        start, start_ns = time.monotonic(), time.time_ns()
        probe.spin_for(WINDOW_S)
        wall, end_ns = time.monotonic() - start, time.time_ns()
        cpu = {name: cpu_seconds(pid) - cpu0[name] for name, pid in pids.items()}
    finally:
        suite.send_signal(signal.SIGINT)
        code = suite.wait(timeout=120)
        probe.spin_for(0.5)
    probe.close()
    if code != 0:       # e.g. a node killed at the stop: its bag may be unfinished
        tail = '\n'.join(log_path.read_text().splitlines()[-40:])
        raise RuntimeError(f'{label}: nv-suite exited with code {code}:\n{tail}')
    figures = {ns: window_figures(record_dir / ns, start_ns, end_ns) for ns in namespaces}
    batches = sum(f[0] for f in figures.values())
    latencies = [t for f in figures.values() for t in f[1]]
    per_role = collections.defaultdict(float)
    for name, seconds in cpu.items():
        per_role[name.split('/')[1]] += seconds
    result = {
        'label': label, 'sensors': sensors, 'time_scale': time_scale, 'shots': shots,
        'probe_counts': probe_counts, 'window_s': round(wall, 3), 'batches': batches,
        'batches_per_s': round(batches / wall, 1),
        'cores': {role: round(seconds / wall, 3) for role, seconds in per_role.items()},
        'cpu_ms_per_batch': {role: round(1e3 * seconds / max(batches, 1), 3)
                             for role, seconds in per_role.items()},
        'suite_cpu_ms_per_batch': round(1e3 * sum(per_role.values()) / max(batches, 1), 3),
        'latency_s': {'p50': _quantile(latencies, 0.5), 'p99': _quantile(latencies, 0.99),
                      'matched': len(latencies)},
        'recorded_vs_published': {ns: [f[2], f[3]] for ns, f in figures.items()},
        # Cramér-Rao variance / posterior variance (1: at the bound): the window's median.
        'efficiency_median': {ns: _quantile(f[4], 0.5) for ns, f in figures.items()},
        'exit_code': suite.returncode}
    roles = ', '.join(f'{role} {ms:.2f}' for role, ms in
                      sorted(result['cpu_ms_per_batch'].items(), key=lambda item: -item[1]))
    p50, p99 = (result['latency_s'][q] for q in ('p50', 'p99'))
    print(f'  {label}{" (probe on counts)" if probe_counts else ""}: '
          f'{result["batches_per_s"]} batches/s, suite '
          f'{result["suite_cpu_ms_per_batch"]:.2f} ms CPU per batch ({roles}); latency p50 '
          f'{p50 and round(p50 * 1e3, 1)}, p99 {p99 and round(p99 * 1e3, 1)} ms; recorded / '
          f'published {result["recorded_vs_published"]}; efficiency (median) '
          f'{ {ns: e and round(e, 3) for ns, e in result["efficiency_median"].items()} }',
          flush=True)
    return result


def floor(rate, executor, seconds=WINDOW_S):
    """Return the CPU ms per message of an empty publisher / subscriber pair at ``rate``."""
    sub = subprocess.Popen([sys.executable, '-c', FLOOR, 'sub', str(rate), executor],
                           start_new_session=True)
    pub = subprocess.Popen([sys.executable, '-c', FLOOR, 'pub', str(rate), executor],
                           start_new_session=True)
    try:
        time.sleep(WARMUP_S)
        cpu0 = cpu_seconds(pub.pid) + cpu_seconds(sub.pid)
        time.sleep(seconds)
        cpu = cpu_seconds(pub.pid) + cpu_seconds(sub.pid) - cpu0
    finally:
        for process in (pub, sub):
            process.send_signal(signal.SIGINT)
            process.wait(timeout=30)
    per_message = 1e3 * cpu / (rate * seconds)
    print(f'  floor ({executor} executor): empty pub/sub pair at {rate}/s: {per_message:.3f} '
          'ms CPU per message', flush=True)
    return {'rate_per_s': rate, 'executor': executor, 'cpu_ms_per_message': round(per_message, 4)}


def main():
    """Run the cases and the floor; write the results."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--cases', nargs='+', default=list(DEFAULT_CASES),
                        choices=sorted(CASES), help='the cases to run')
    parser.add_argument('--probe-counts', action='store_true',
                        help='the probe also takes every counts batch (a fourth reader)')
    parser.add_argument('--suite-arg', action='append', default=[], metavar='ARG',
                        help='one more argument of nv-suite (repeat: --suite-arg=--compose)')
    args = parser.parse_args()
    os.environ['ROS_DOMAIN_ID'] = DOMAIN_ID
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    print('\n'.join(_common.machine()))
    _common.header(f'(s) the suite per batch: {", ".join(args.cases)}')
    with tempfile.TemporaryDirectory(prefix='nv-bench-suite-') as workdir:
        cases = [run_case(label, workdir, args.probe_counts, args.suite_arg)
                 for label in args.cases]
    real_time = next((c for c in cases if c['label'] == 'rt-1000-k1'), None)
    rate = int(round(real_time['batches_per_s'])) if real_time else 200
    results = {'window_s': WINDOW_S, 'warmup_s': WARMUP_S, 'cases': cases,
               'floor': floor(rate, 'events'),
               'floor_single_threaded': floor(rate, 'single_threaded')}
    _common.write_json('bench_suite', results)
    return 0


if __name__ == '__main__':
    sys.exit(main())
