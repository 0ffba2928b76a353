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
(s2) The estimator node's work per batch, without the middleware: its callback on recorded counts.

Records ``--seconds`` (15) of ``nv-suite`` at its defaults (domain ``NV_BENCH_DOMAIN``, 135),
then, in this process, feeds the bag's ``PhotonCounts`` (deserialised first, as rclpy hands
them over) to a fresh ``EstimatorNode``'s callback (with the suite's parameter file
``nv_suite.yaml``, as in the suite: before 2026-12-21 20:00 without it, an estimate per batch),
one after the other: the first
``--warmup`` (500: the localisation) untimed, the rest timed; ``--repeats`` (3) fresh nodes,
the median. What is measured is the node's own Python work per batch (validation, filter
update, summary, messages built and published, the Fisher diagnostics when due), not the
executor's wake-ups and the middleware's deliveries, which ``bench_suite.py`` measures with
the rest. Needs ``source scripts/env.sh``; not in ``run_all.py`` (~1 min).
"""

import _common

import argparse  # noqa: I100, I202
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

from mcap.reader import make_reader
from nv_recording import bag


def recorded_counts(bag_dir):
    """Return the raw CDR of every ``/nv/counts`` message of the bag, in order."""
    raw = []
    for path in bag.mcap_paths(bag_dir):
        with open(path, 'rb') as stream:
            for _, _, message in make_reader(stream).iter_messages(topics=['/nv/counts']):
                raw.append(bytes(message.data))
    return raw


def main():
    """Record, then time the callback."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seconds', type=float, default=15.0)
    parser.add_argument('--warmup', type=int, default=500)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--profile', metavar='FILE', help='also write a cProfile of one node')
    args = parser.parse_args()
    print('\n'.join(_common.machine()))
    _common.header('(s2) the estimator callback on recorded counts')
    with tempfile.TemporaryDirectory(prefix='nv-bench-callback-') as workdir:
        subprocess.run(['nv-suite', '--domain-id', os.environ.get('NV_BENCH_DOMAIN', '135'),
                        '--duration', str(args.seconds), '--record', workdir],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        raw = recorded_counts(Path(workdir) / 'nv')
    import rclpy
    from rclpy.serialization import deserialize_message
    from nv_msgs_py.msg import PhotonCounts
    from nv_estimator.estimator_node import EstimatorNode
    msgs = [deserialize_message(data, PhotonCounts) for data in raw]
    if len(msgs) <= args.warmup:
        print(f'error: {len(msgs)} batches recorded, not more than --warmup', file=sys.stderr)
        return 2
    # The node's parameters in the suite: nv_suite.yaml (an estimate every 20 ms of lab time).
    from ament_index_python.packages import get_package_share_directory
    params = Path(get_package_share_directory('nv_bringup')) / 'config' / 'nv_suite.yaml'
    rclpy.init(args=['bench', '--ros-args', '--log-level', 'warn', '--params-file', str(params)])
    times = []
    for _ in range(args.repeats):
        node = EstimatorNode()
        for msg in msgs[:args.warmup]:
            node._on_counts(msg)
        start = time.perf_counter()
        for msg in msgs[args.warmup:]:
            node._on_counts(msg)
        times.append((time.perf_counter() - start) / (len(msgs) - args.warmup))
        node.destroy_node()
    if args.profile:
        import cProfile
        node = EstimatorNode()
        for msg in msgs[:args.warmup]:
            node._on_counts(msg)
        profiler = cProfile.Profile()
        profiler.runcall(lambda: [node._on_counts(msg) for msg in msgs[args.warmup:]])
        profiler.dump_stats(args.profile)
        node.destroy_node()
    rclpy.try_shutdown()
    per_batch_ms = 1e3 * statistics.median(times)
    print(f'  {len(msgs)} batches recorded; callback {per_batch_ms:.3f} ms per batch '
          f'(median of {args.repeats}, {len(msgs) - args.warmup} batches each after '
          f'{args.warmup})')
    _common.write_json('bench_estimator_callback', {
        'batches': len(msgs), 'warmup': args.warmup, 'repeats': args.repeats,
        'callback_ms_per_batch': per_batch_ms,
        'runs_ms_per_batch': [1e3 * t for t in times]})
    return 0


if __name__ == '__main__':
    sys.exit(main())
