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
(m) The recorder's sustained rate without loss, and the bytes per hour of the default demo.

Needs the built workspace (``source scripts/env.sh``; the ``recorder`` executable started where
``ros2 run`` finds it); not part of ``run_all.py``. DDS domain 124 (``NV_BENCH_DOMAIN``),
localhost discovery.

(a) A feed in this process publishes pre-serialized messages (``Publisher.publish`` of the
CDR bytes, so the feed is not the bottleneck) at a set rate for ``STEP_S`` seconds on absolute
deadlines, realistic ones (their compression is that of a run): ``PhotonCounts`` of the
d = 10 program (``lookup(10, 3.0)``, 10^4 shots, program embedded), ``POOL`` consecutive
batches of the simulated sensor at 305 K (histograms, ``batch_seq`` and lab times of a run),
on ``/nv/counts`` (``COUNTS_QOS``), or ``TemperatureEstimate`` on ``/nv/estimate``
(``RESULTS_QOS``), the posterior summaries of ``TemperatureFilter`` over those batches; the
pool is cycled with the header stamp of each message set anew (unique, as in a run). For each
rate a new ``recorder`` process (default parameters: zstd chunks of 1 MiB, flush every 1 s)
records into a new bag; after the step and ``SETTLE_S`` it gets SIGINT and finishes the file;
the messages in the bag (its summary statistics) are compared with those sent. Sustained: none
lost and the feed achieved >= ``KEEP_UP`` x the rate. The rate rises through ``RATES`` until a
step is not sustained. Reported: messages/s, MB/s of message data (CDR) and of file, the
recorder's CPU share (``/proc/<pid>/stat``, utime + stime over the step's wall time).
Compared with the suite's own peak rate: the backend at ``time_scale:=0`` makes ~1500
batches/s (bench (g)); the real sensor at 10^4 shots ~40.

(b) The default demo (``nv-suite`` = ``python -m nv_bringup.supervisor --no-record``:
sequencer, backend at real time, estimator, ``nv_suite.yaml``) with this bench's recorder, for
``DEMO_S`` seconds: bytes of the bag per hour of lab time (the lab time covered by the recorded
``/nv/counts``), and per topic.
(c) Splits (``--splits`` runs only this part): the counts feed of (a) at ``SPLIT_RATE`` (4x
the suite's peak) for ``SPLIT_STEP_S`` seconds into a recorder that splits every 0.1 s
(``split_duration_s``) or every 1 MB (``split_size_bytes``): messages sent and recorded, files,
the writer's peak backlog (from the recorder's own ``/diagnostics`` in the bag).
Results go to ``bench/results/bench_recorder.json``.
"""

import _common
from _ros import cpu_seconds, executable_path

import os  # noqa: I100, I202
from pathlib import Path
import signal
import struct
import subprocess
import sys
import tempfile
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
from nv_bridge.qos import COUNTS_QOS, RESULTS_QOS
from nv_bridge.to_msg import estimate_to_msg, photon_counts_to_msg
from nv_core.angle_table import load_default_angle_table
from nv_core.inference import TemperatureFilter
from nv_core.simulation import SimulatedSensor
from nv_core.simulation.trajectories import ConstantTrajectory
from nv_msgs_py.msg import PhotonCounts, TemperatureEstimate
from nv_recording import bag
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message

DOMAIN_ID = os.environ.get('NV_BENCH_DOMAIN', '124')
STEP_S = 3.0
SETTLE_S = 1.5
KEEP_UP = 0.97
RATES = (250, 500, 1000, 1500, 2000, 3000, 4000, 6000, 8000, 12000)
DEMO_S = 30.0
SHOTS = 10_000
#: (c): the rate (4x the suite's peak of ~1500 batches/s), the step, the splits.
SPLIT_RATE = 6000
SPLIT_STEP_S = 10.0
SPLITS = (('split_duration_s', 0.1), ('split_size_bytes', 1_000_000))
#: Distinct messages of each kind in the feed (cycled, with unique stamps).
POOL = 3000
STAMP = struct.Struct('<iI')


def sample_messages():
    """Return the serialized ``PhotonCounts`` and ``TemperatureEstimate`` pools of the feed."""
    program = load_default_angle_table().lookup(10, 3.0).program().replace(shots=SHOTS)
    sensor = SimulatedSensor(ConstantTrajectory(305.0), np.random.default_rng(5))
    sensor.arm(program)
    filt = TemperatureFilter(295.0, 315.0)
    counts_pool, estimate_pool = [], []
    for _ in range(POOL):
        batch = sensor.run()
        counts = photon_counts_to_msg(program, batch.histogram, batch_seq=batch.batch_seq,
                                      backend_instance_id='bench-recorder-feed',
                                      lab_time_start_s=batch.lab_start_s,
                                      lab_time_end_s=batch.lab_end_s, program_id='bench/d10')
        counts.header.frame_id = 'nv'
        counts_pool.append(serialize_message(counts))
        filt.update(program, batch.histogram, lab_time_end_s=batch.lab_end_s,
                    lab_span_s=batch.lab_end_s - batch.lab_start_s)
        summary = filt.summary()
        estimate = estimate_to_msg(summary)
        estimate.header.frame_id = 'nv'
        estimate_pool.append(serialize_message(estimate))
    return {'/nv/counts': (PhotonCounts, COUNTS_QOS, counts_pool),
            '/nv/estimate': (TemperatureEstimate, RESULTS_QOS, estimate_pool)}


def stamped(data, index):
    """Return CDR bytes ``data`` with the header stamp set to ``index`` ms (unique)."""
    # Little-endian CDR: 4 bytes of encapsulation, then header.stamp.sec, .nanosec.
    return data[:4] + STAMP.pack(index // 1000, (index % 1000) * 1_000_000) + data[12:]


def bag_counts(bag_dir):
    """Return ``({topic: messages}, file bytes)`` of a finished bag (its summaries)."""
    counts, size = {}, 0
    for path in bag.mcap_paths(bag_dir):
        size += path.stat().st_size
        with open(path, 'rb') as stream:
            summary = make_reader(stream).get_summary()
        for channel_id, n in summary.statistics.channel_message_counts.items():
            topic = summary.channels[channel_id].topic
            counts[topic] = counts.get(topic, 0) + n
    return counts, size


class Bench:
    """The feed node of the benchmark process."""

    def __init__(self):
        rclpy.init()
        self.node = rclpy.create_node('nv_bench_recorder_feed', namespace='nv')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def spin_until(self, condition, timeout, what):
        """Spin until ``condition()``; raise after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise RuntimeError(f'timed out after {timeout} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        """Destroy the node."""
        self.node.destroy_node()
        rclpy.shutdown()


def start_recorder(output, log, *parameters):
    """Start a ``recorder`` process writing ``output`` (``parameters``: more ``name:=value``)."""
    extra = [item for parameter in parameters for item in ('-p', parameter)]
    return subprocess.Popen([executable_path('nv_recording', 'nv-recorder'), '--ros-args', '-p',
                             f'output:={output}', *extra], stdin=subprocess.DEVNULL, stdout=log,
                            stderr=subprocess.STDOUT, env=dict(os.environ),
                            start_new_session=True)


def stop(process, sig=signal.SIGINT, timeout=60.0):
    """Stop a child process (by its id) with ``sig``; SIGKILL after ``timeout``."""
    if process.poll() is None:
        process.send_signal(sig)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode


def one_step(bench, publisher, pool, topic, rate, workdir, log, parameters=(), step_s=STEP_S):
    """Record ``rate`` messages/s for ``step_s`` s; return the step's record."""
    tag = '_'.join(p.split(':=')[0] for p in parameters)
    output = Path(workdir) / f'{topic.strip("/").replace("/", "_")}_{rate}{tag}'
    recorder = start_recorder(output, log, *parameters)
    try:
        bench.spin_until(lambda: publisher.get_subscription_count() >= 1, 60.0,
                         'the recorder subscribed')
        bench.executor.spin_once(timeout_sec=0.5)
        count = int(round(rate * step_s))
        messages = [stamped(pool[i % len(pool)], i) for i in range(count)]
        cpu0 = cpu_seconds(recorder.pid)
        t0 = time.perf_counter()
        last = t0
        for i in range(count):
            delay = t0 + i / rate - time.perf_counter()
            if delay > 0.0:
                time.sleep(delay)
            last = time.perf_counter()
            publisher.publish(messages[i])
        sent_wall = last - t0
        end = time.monotonic() + SETTLE_S
        while time.monotonic() < end:
            bench.executor.spin_once(timeout_sec=0.05)
        cpu = cpu_seconds(recorder.pid) - cpu0
        wall = time.perf_counter() - t0
    finally:
        code = stop(recorder)
    recorded, size = bag_counts(output)
    got = recorded.get(topic, 0)
    achieved = (count - 1) / sent_wall if sent_wall > 0 else float('inf')
    record = {'topic': topic, 'rate_per_s': rate, 'sent': count, 'recorded': got,
              'lost': count - got, 'achieved_per_s': round(achieved, 1),
              'message_bytes': len(pool[0]),
              'data_mb_per_s': round(rate * len(pool[0]) / 1e6, 4),
              'file_bytes': size, 'file_mb_per_s': round(size / STEP_S / 1e6, 4),
              'recorder_cpu_share': round(cpu / wall, 3), 'recorder_exit_code': code,
              'files': len(bag.mcap_paths(output)), 'peak_backlog': peak_backlog(output),
              'sustained': got == count and achieved >= KEEP_UP * rate and code == 0}
    print(f'  {topic} {rate:6d}/s: sent {count}, recorded {got}, feed {achieved:8.1f}/s, '
          f'{record["data_mb_per_s"]:.3f} MB/s data, file {size / 1e6:.3f} MB, recorder CPU '
          f'{record["recorder_cpu_share"]:.2f}: '
          f'{"sustained" if record["sustained"] else "NOT sustained"}', flush=True)
    return record


def peak_backlog(bag_dir):
    """Return the largest ``peak_backlog`` of the recorder's own recorded /diagnostics."""
    peak = None
    for path in bag.mcap_paths(bag_dir):
        with open(path, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, _, _, decoded in reader.iter_decoded_messages(topics=['/diagnostics']):
                for status in decoded.status:
                    for kv in status.values:
                        if kv.key == 'peak_backlog':
                            peak = max(peak or 0, int(kv.value))
    return peak


def part_c(bench, workdir, log):
    """Run (c): the counts feed at SPLIT_RATE into a recorder that splits; return records."""
    _common.header(f'(c) splits at {SPLIT_RATE}/s for {SPLIT_STEP_S:g} s')
    msg_type, qos, pool = sample_messages()['/nv/counts']
    publisher = bench.node.create_publisher(msg_type, '/nv/counts', qos)
    records = []
    for name, value in SPLITS:
        record = one_step(bench, publisher, pool, '/nv/counts', SPLIT_RATE, workdir, log,
                          (f'{name}:={value}',), SPLIT_STEP_S)
        record['split'] = {name: value}
        print(f'    {name} {value}: {record["files"]} files, writer peak backlog '
              f'{record["peak_backlog"]} messages, lost {record["lost"]}', flush=True)
        records.append(record)
    bench.node.destroy_publisher(publisher)
    return records


def part_a(bench, workdir, log):
    """Run (a) for both message kinds; return the records and the best rates."""
    _common.header('(a) recorder: sustained rate without loss')
    records, best = [], {}
    for topic, (msg_type, qos, pool) in sample_messages().items():
        publisher = bench.node.create_publisher(msg_type, topic, qos)
        best[topic] = 0
        for rate in RATES:
            record = one_step(bench, publisher, pool, topic, rate, workdir, log)
            records.append(record)
            if not record['sustained']:
                break
            best[topic] = rate
        bench.node.destroy_publisher(publisher)
    return records, best


def part_b(workdir, log):
    """Run (b): the default demo with a recorder; return bytes per hour of lab time."""
    _common.header(f'(b) default demo ({DEMO_S:g} s) recorded')
    output = Path(workdir) / 'demo'
    recorder = start_recorder(output, log)
    supervisor = subprocess.Popen(
        [sys.executable, '-m', 'nv_bringup.supervisor', '--duration', str(DEMO_S),
         '--no-record'],
        stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ),
        start_new_session=True)
    try:
        supervisor.wait(timeout=DEMO_S + 120.0)
    finally:
        stop(supervisor)
        time.sleep(1.0)
        stop(recorder)
    recorded, size = bag_counts(output)
    starts, ends = [], []
    per_topic_bytes = {}
    for path in bag.mcap_paths(output):
        with open(path, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages():
                per_topic_bytes[channel.topic] = (per_topic_bytes.get(channel.topic, 0)
                                                  + len(message.data))
                if channel.topic == '/nv/counts':
                    starts.append(decoded.lab_time_start_s)
                    ends.append(decoded.lab_time_end_s)
    lab_s = (max(ends) - min(starts)) if ends else float('nan')
    result = {'demo_wall_s': DEMO_S, 'file_bytes': size, 'messages': recorded,
              'message_data_bytes': per_topic_bytes, 'lab_time_s': lab_s,
              'bytes_per_lab_hour': size / lab_s * 3600.0,
              'data_bytes_per_lab_hour': {t: b / lab_s * 3600.0
                                          for t, b in per_topic_bytes.items()}}
    print(f'  {size / 1e6:.3f} MB for {lab_s:.1f} s of lab time: '
          f'{result["bytes_per_lab_hour"] / 1e6:.1f} MB per hour of lab time', flush=True)
    for topic, b in sorted(per_topic_bytes.items()):
        print(f'    {topic}: {recorded.get(topic, 0)} messages, '
              f'{b / lab_s * 3600.0 / 1e6:.2f} MB/h of CDR', flush=True)
    return result


def main():
    """Run (a), (b) and (c), or (c) only with ``--splits``; write the results."""
    splits_only = '--splits' in sys.argv[1:]
    os.environ['ROS_DOMAIN_ID'] = DOMAIN_ID
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    print('\n'.join(_common.machine()))
    with tempfile.TemporaryDirectory(prefix='nv-bench-recorder-') as workdir:
        log_path = Path(workdir) / 'children.log'
        with open(log_path, 'w') as log:
            bench = Bench()
            try:
                records, best = ([], {}) if splits_only else part_a(bench, workdir, log)
                splits = part_c(bench, workdir, log)
            finally:
                bench.close()
            demo = None if splits_only else part_b(workdir, log)
    results = {'step_s': STEP_S, 'rates': list(RATES), 'steps': records,
               'largest_sustained_per_s': best, 'suite_peak_batches_per_s': 1500,
               'demo': demo, 'splits': splits}
    if splits_only:
        _common.write_json('bench_recorder_splits', results)
        return 0 if all(r['lost'] == 0 for r in splits) else 1
    for topic, rate in best.items():
        print(f'largest sustained {topic}: {rate}/s (suite peak ~1500 batches/s: '
              f'{rate / 1500:.1f}x)')
    _common.write_json('bench_recorder', results)
    return 0


if __name__ == '__main__':
    sys.exit(main())
