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
(q) The loop left running: the suite at its launch defaults for 20 lab minutes, real processes.

``nv-suite`` (the launch file's nodes and parameter file, ``nv_suite.yaml``: closed loop from
localisation, the ``auto`` target, 1000 shots per batch, the truth constant at 305 K, the
prior [295, 315] K, recording on) on its own ``ROS_DOMAIN_ID`` (``--domain-id``, 94) with
localhost discovery, the backend at ``--time-scale`` (1: the launch default, ~210-300
batches/s; the estimator's pace is the limit), until the estimates are stamped ``--lab-s``
(1200) lab seconds after the start. The benchmark process listens on ``/diagnostics`` and
``/nv/estimate`` and reports, from the nodes' own counters: the estimator's widenings back
to the prior (``widened``), batches used and lost; the sequencer's hand-overs and lost locks
(``handovers``, ``lost_locks``: tracking -> localising) and its state; the last estimate
against the truth. The aim
(issue 19): 0 widenings and 0 lost locks, one hand-over.

Needs ``source scripts/env.sh`` (the built workspace). Not in ``run_all.py``: ~21 min of wall
time at the defaults. Results go to ``bench/results/bench_loop_soak.json`` (``--out``).
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import argparse  # noqa: I100, I202
import os
import signal
import subprocess
import sys
import tempfile
import time

from diagnostic_msgs.msg import DiagnosticArray
from nv_bridge.qos import RESULTS_QOS
from nv_msgs_py.msg import TemperatureEstimate
import rclpy
from rclpy.executors import SingleThreadedExecutor

#: The truth of nv_suite.yaml [K].
TRUTH_K = 305.0


def build_parser():
    """Return the argument parser of the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--lab-s', type=float, default=1200.0,
                        help='lab seconds to run (1200)')
    parser.add_argument('--time-scale', type=float, default=1.0,
                        help="the backend's time_scale (1: the launch default)")
    parser.add_argument('--domain-id', type=int, default=94, help='ROS_DOMAIN_ID (94)')
    parser.add_argument('--out', default=None, help='JSON results path')
    return parser


class Listener:
    """The benchmark's subscriptions: the nodes' diagnostics and the estimates."""

    def __init__(self, node):
        self.values = {}
        self.estimates = 0
        self.last = None
        node.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 100)
        node.create_subscription(TemperatureEstimate, '/nv/estimate', self._estimate,
                                 RESULTS_QOS)

    def _diagnostics(self, msg):
        for status in msg.status:
            name = status.name.rsplit('/', 1)[-1]
            self.values[name] = {kv.key: kv.value for kv in status.values}

    def _estimate(self, msg):
        self.estimates += 1
        self.last = msg

    def lab_s(self):
        """Lab time of the last estimate [s] (0 before the first)."""
        if self.last is None:
            return 0.0
        return self.last.header.stamp.sec + 1e-9 * self.last.header.stamp.nanosec


def main(argv=None):
    """Run the suite, print the counters and write the JSON."""
    args = build_parser().parse_args(argv)
    if not args.lab_s > 0.0 or not args.time_scale >= 0.0:
        print('error: expected --lab-s > 0 and --time-scale >= 0', file=sys.stderr)
        return 2
    os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    _common.header(f'(q) the loop left running: nv-suite defaults for {args.lab_s:g} lab s, '
                   f'time_scale {args.time_scale:g}, domain {args.domain_id}')
    record = tempfile.mkdtemp(prefix='nv-soak-')
    suite = subprocess.Popen(
        ['nv-suite', '--domain-id', str(args.domain_id), '--record', os.path.join(record, 'bag'),
         '--param', f'sim_backend:time_scale={args.time_scale}'],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node('nv_bench_loop_soak')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    listen = Listener(node)
    t0 = time.monotonic()
    next_print = t0
    deadline = t0 + 60.0 + 3.0 * args.lab_s / max(args.time_scale, 0.25)
    try:
        while listen.lab_s() < args.lab_s:
            executor.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            if suite.poll() is not None:
                raise RuntimeError(f'nv-suite exited early with {suite.returncode}')
            if now > deadline:
                raise RuntimeError(f'no {args.lab_s:g} lab s after {now - t0:.0f} s')
            if now >= next_print:
                next_print = now + 60.0
                est = listen.values.get('nv_estimator', {})
                seq = listen.values.get('nv_sequencer', {})
                print(f'  {now - t0:6.0f} s wall, {listen.lab_s():7.1f} lab s: '
                      f"{est.get('batches', '?')} batches, widened {est.get('widened', '?')}, "
                      f"{seq.get('state', '?')}, lost locks {seq.get('lost_locks', '?')}",
                      file=sys.stderr, flush=True)
        wall = time.monotonic() - t0
        # One more round of diagnostics (period 1 s) with the final counters.
        settle = time.monotonic() + 2.5
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.1)
    finally:
        os.killpg(suite.pid, signal.SIGINT)
        code = suite.wait(timeout=60)
        node.destroy_node()
        rclpy.shutdown()
    est = listen.values.get('nv_estimator', {})
    seq = listen.values.get('nv_sequencer', {})
    last = listen.last
    result = {
        'lab_s': listen.lab_s(), 'wall_s': wall, 'suite_exit_code': code,
        'estimator': est, 'sequencer': seq, 'estimates_received': listen.estimates,
        'widened': int(est.get('widened', -1)), 'lost_locks': int(seq.get('lost_locks', -1)),
        'handovers': int(seq.get('handovers', -1)), 'state': seq.get('state'),
        'final': {'mean_k': last.mean_k, 'std_k': last.std_k,
                  'credible_low_k': last.credible_low_k,
                  'credible_high_k': last.credible_high_k, 'modes': last.modes},
        'truth_k': TRUTH_K,
        'truth_in_interval': bool(last.credible_low_k <= TRUTH_K <= last.credible_high_k),
        'recording': record,
    }
    print(f"lab {result['lab_s']:.1f} s in {wall:.0f} s wall: estimator batches "
          f"{est.get('batches')}, lost {est.get('lost_batches')}, gaps {est.get('gaps')}, "
          f"widened {result['widened']}; sequencer {result['state']}, hand-overs "
          f"{result['handovers']}, lost locks {result['lost_locks']}, retunes "
          f"{seq.get('retunes')}; last estimate {last.mean_k:.5f} +- {last.std_k:.2g} K "
          f"(truth {TRUTH_K} K {'inside' if result['truth_in_interval'] else 'OUTSIDE'} its "
          f'interval); nv-suite exit {code}; bag {record}')
    _common.write_json('bench_loop_soak', {'arguments': vars(args), 'results': result},
                       path=args.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
