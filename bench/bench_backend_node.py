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
(g) Batches per second of the backend node end to end: sim_backend process -> a subscriber.

Needs the built workspace: run after ``source scripts/env.sh`` (rclpy, the ``nv_*`` packages
and the ``sim_backend`` executable from ``ros_ws/install``); not part of ``run_all.py``, which
runs the ROS-free benchmarks only. The built ``sim_backend`` executable runs as a subprocess in
DDS domain 97 (``ROS_DOMAIN_ID``, override with ``NV_BENCH_DOMAIN``), discovery limited to
localhost, with ``time_scale:=0`` (as fast as possible), a random-walk true temperature
(D = 0.01 K^2/s: a new temperature every batch) and seed 1. This process publishes the shipped
d = 10 program (angle table ``lookup(10, 3.0)``, 10^4 shots per batch) on ``/nv/program``
(``PROGRAM_QOS``) and subscribes ``/nv/counts`` (``COUNTS_QOS``). After a warm-up of
``WARMUP_S`` it counts the batches received in ``REPEATS`` windows of ``WINDOW_S`` each and
reports the median rate, the batches the backend produced in the window (from ``batch_seq``;
produced - received = lost from the subscriber's keep-last queue), the backend's CPU share
(utime + stime from ``/proc/<pid>/stat`` over the window / wall time; 1.0 = one core busy)
and this process's, and the ratio against the aim of 1000 batches/s. Results go to
``bench/results/bench_backend_node.json``.
"""

import _common
from _ros import Children, cpu_seconds, executable_path, spin_for, spin_until

import os  # noqa: I100, I202
import statistics
import sys
import time

from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core.angle_table import load_default_angle_table
from nv_msgs_py.msg import PhotonCounts
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
import rclpy
from rclpy.executors import SingleThreadedExecutor

SHOTS = 10_000
WARMUP_S = 2.0
WINDOW_S = 5.0
AIM_BATCHES_PER_S = 1000.0
DOMAIN_ID = os.environ.get('NV_BENCH_DOMAIN', '97')
#: The backend runs this benchmark's programs (its node, below, is the sender).
BACKEND_ARGS = ['-p', 'time_scale:=0.0', '-p', 'random_walk_k2_per_s:=0.01', '-p', 'seed:=1',
                '-p', 'program_sources:=[/nv_bench_backend_node]']


class Counter:
    """The subscriber's callback: counts batches and keeps the last ``batch_seq``."""

    def __init__(self):
        self.received = 0
        self.last_seq = -1

    def __call__(self, msg):
        self.received += 1
        self.last_seq = msg.batch_seq


def main():
    """Run the benchmark and write its JSON."""
    _common.header('(g) backend node end to end: batches/s, d = 10, 10^4 shots, time_scale 0')
    os.environ['ROS_DOMAIN_ID'] = DOMAIN_ID
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    executable = executable_path('nv_sim_backend', 'nv-sim-backend')
    program = load_default_angle_table().lookup(10, 3.0).program().replace(shots=SHOTS)
    rclpy.init()
    node = rclpy.create_node('nv_bench_backend_node')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    counter = Counter()
    sub = node.create_subscription(PhotonCounts, '/nv/counts', counter, COUNTS_QOS)
    publisher = node.create_publisher(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
    children = Children()
    backend = children.start([executable, '--ros-args', *BACKEND_ARGS])
    runs = []
    try:
        spin_until(executor, lambda: sub.get_publisher_count() >= 1
                   and publisher.get_subscription_count() >= 1, 60.0, 'the backend')
        publisher.publish(program_to_msg(program, program_id='bench/d10'))
        spin_until(executor, lambda: counter.received > 0, 60.0, 'a first batch')
        spin_for(executor, WARMUP_S)
        for _ in range(_common.REPEATS):
            received0, seq0 = counter.received, counter.last_seq
            cpu0, own0 = cpu_seconds(backend.pid), time.process_time()
            t0 = time.monotonic()
            spin_for(executor, WINDOW_S)
            wall = time.monotonic() - t0
            cpu1, own1 = cpu_seconds(backend.pid), time.process_time()
            received = counter.received - received0
            produced = counter.last_seq - seq0
            run = {'wall_s': round(wall, 3), 'received': received, 'produced': produced,
                   'received_per_s': received / wall, 'produced_per_s': produced / wall,
                   'backend_cpu_share': (cpu1 - cpu0) / wall,
                   'subscriber_cpu_share': (own1 - own0) / wall}
            runs.append(run)
            print(f'  {run["received_per_s"]:8.1f} batches/s received, '
                  f'{run["produced_per_s"]:8.1f} produced, backend CPU '
                  f'{run["backend_cpu_share"]:.2f}, subscriber CPU '
                  f'{run["subscriber_cpu_share"]:.2f}', flush=True)
    finally:
        children.close()
        node.destroy_node()
        rclpy.shutdown()
    if backend.returncode not in (0, -15):
        print(f'warning: the backend exited with {backend.returncode}', file=sys.stderr)
    median = {key: statistics.median(run[key] for run in runs)
              for key in ('received_per_s', 'produced_per_s', 'backend_cpu_share',
                          'subscriber_cpu_share')}
    ratio = median['received_per_s'] / AIM_BATCHES_PER_S
    print(f'median: {median["received_per_s"]:.1f} batches/s received '
          f'({median["produced_per_s"]:.1f} produced), {median["received_per_s"] * SHOTS:.3g} '
          f'shots/s, backend CPU share {median["backend_cpu_share"]:.2f}, subscriber '
          f'{median["subscriber_cpu_share"]:.2f}; {ratio:.2f}x the aim of '
          f'{AIM_BATCHES_PER_S:g} batches/s')
    _common.write_json('bench_backend_node', {
        'program': 'lookup(10, 3.0), shots 1e4', 'backend_args': BACKEND_ARGS,
        'domain_id': DOMAIN_ID, 'warmup_s': WARMUP_S, 'window_s': WINDOW_S, 'runs': runs,
        'median': median, 'aim_batches_per_s': AIM_BATCHES_PER_S, 'ratio_to_aim': ratio})


if __name__ == '__main__':
    main()
