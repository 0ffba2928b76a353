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
(j) The largest batch rate the estimator node sustains, as real processes.

Needs the built workspace: run after ``source scripts/env.sh`` (rclpy, the ``nv_*`` packages
and the ``estimator`` and ``sim_backend`` executables from ``ros_ws/install``, started where
``ros2 run`` finds them); not part of ``run_all.py``. All processes run in DDS domain 121
(``ROS_DOMAIN_ID``, override with ``NV_BENCH_DOMAIN``), discovery limited to localhost. The
program is the phase-optimised Ramsey with tau = 0.1 us (t_cyc = 2.5 us), the estimator's prior
[303.5, 306.5] K (inside one fringe: a unimodal posterior), true temperature 305 K. The
estimator is measured from its own ``/diagnostics`` (once a second, stamped with its clock):
the batches it used and the batches it lost (``batch_seq`` gaps) between two messages; CPU
shares (utime + stime from ``/proc/<pid>/stat`` / wall time; 1.0 = one core busy) are read at
the arrival of each message. Every configuration starts the filter again from its prior (a
set-parameters request) and sets ``publish_period_s`` (lab time; 0: every batch).

(a) ``sim_backend`` at ``time_scale:=0`` (as fast as possible) -> estimator, 10^3 and 10^4
shots per batch, ``publish_period_s`` 0, 0.01, 0.1: after a warm-up of ``WARMUP_INTERVALS``
diagnostics intervals (``PIPELINE_WARMUP_INTERVALS`` more for the first),
``RUNS_A`` runs of ``RUN_INTERVALS`` intervals each; medians of the
batches/s used, the batches/s lost (the backend outruns the estimator: its keep-last-100
queue drops the oldest) and the CPU shares of the estimator and the backend.

(b) A paced feed: this script with ``--feed`` as a second process publishes pre-built
``PhotonCounts`` (10^3 shots, histograms from ``nv_core.photons.sample_histogram`` at 305 K,
program embedded, consecutive ``batch_seq`` and lab times) at a set rate in steps of
``STEP_S``. The rate rises by ``LADDER`` per step from ``START_FRACTION`` x the rate of (a)
(at least ``MIN_START_PER_S`` and ``START_FRACTION`` x the previous period's result) until a
step is not sustained, then ``BISECTIONS`` bisections (geometric) between the last
sustained and the first failed rate. Sustained: no batch lost, and the estimator used batches
at >= ``KEEP_UP`` x the sent rate over the diagnostics intervals inside the step (so a
backlog that the keep-last-100 queue still absorbs counts as a failure too). Per
``publish_period_s``: the largest sustained rate.

Every rate is also given against the real sensor's natural rate, 1 / (shots x t_cyc): 400
batches/s at 10^3 shots, 40 at 10^4. Results go to ``bench/results/bench_estimator_node.json``.
"""

import _common
from _ros import Children, cpu_seconds, executable_path, spin_until

import json  # noqa: I100, I202
import math
import os
import queue
import statistics
import subprocess
import sys
import tempfile
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from nv_bridge.qos import COUNTS_QOS, DEFAULT_QOS, PROGRAM_QOS
from nv_bridge.to_msg import photon_counts_to_msg, program_to_msg
from nv_core.analysis import optimize_readout_phase
from nv_core.photons import sample_histogram
from nv_core.programs import ramsey
from nv_core.response import response
from nv_msgs_py.msg import PhotonCounts
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

DOMAIN_ID = os.environ.get('NV_BENCH_DOMAIN', '121')
TRUE_K = 305.0
TAU_S = 1e-7
PRIOR_K = (303.5, 306.5)
SHOTS_A = (1_000, 10_000)
SHOTS_B = 1_000
PERIODS_S = (0.0, 0.01, 0.1)
#: (a): diagnostics intervals (1 s) of warm-up after each filter restart, runs, run length.
WARMUP_INTERVALS = 2
PIPELINE_WARMUP_INTERVALS = 4
RUNS_A = 3
RUN_INTERVALS = 2
#: (b): wall time of one rate step [s], the ladder and the criterion.
STEP_S = 3.0
START_FRACTION = 0.6
MIN_START_PER_S = 100.0
LADDER = 1.3
BISECTIONS = 2
KEEP_UP = 0.97
MAX_STEPS = 10
#: Pre-built batches of the feed (cycled; batch_seq and lab times set at each publish).
PREBUILT = 2000
ESTIMATOR_NAME = '/nv/nv_estimator'
#: The backend runs the programs of the benchmark's node (``nv_bench_estimator_node``).
BACKEND_ARGS = ['-p', 'time_scale:=0.0', '-p', f'true_temperature_k:={TRUE_K}',
                '-p', 'seed:=1', '-p', 'program_sources:=[/nv_bench_estimator_node]']
ESTIMATOR_ARGS = ['-p', f'prior_low_k:={PRIOR_K[0]}', '-p', f'prior_high_k:={PRIOR_K[1]}']


def bench_program(shots):
    """Return the benchmark's program: phase-optimised Ramsey, tau 0.1 us, ``shots`` shots."""
    return optimize_readout_phase(ramsey(TAU_S, 0.0, shots=shots)).program


def natural_rate(program):
    """Return the real sensor's batches/s for ``program``: 1 / (shots x t_cyc)."""
    return 1.0 / (program.shots * program.cycle_time_s)


# ------------------------------------------------------------------------- the feed process
def feed_main(shots):
    """
    Run the paced feed (``--feed SHOTS``): publish pre-built batches at commanded rates.

    Reads ``RATE DURATION`` lines on stdin (``quit`` ends), publishes round(RATE x DURATION)
    batches paced at absolute deadlines, and answers one JSON line per command.
    """
    program = bench_program(shots)
    z = float(response(program, TRUE_K).z)
    rng = np.random.default_rng(7)
    span = shots * program.cycle_time_s
    batches = []
    for _ in range(PREBUILT):
        msg = photon_counts_to_msg(program, sample_histogram(z, shots, rng), batch_seq=0,
                                   backend_instance_id='bench-feed', program_id='bench/feed')
        msg.header.frame_id = 'nv'
        batches.append(msg)
    rclpy.init()
    node = rclpy.create_node('nv_bench_feed')
    publisher = node.create_publisher(PhotonCounts, '/nv/counts', COUNTS_QOS)
    deadline = time.monotonic() + 60.0
    while publisher.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            raise RuntimeError('the feed found no subscriber of /nv/counts')
        time.sleep(0.05)
    print('ready', flush=True)
    seq = 0
    for line in sys.stdin:
        words = line.split()
        if not words or words[0] == 'quit':
            break
        rate, duration = float(words[0]), float(words[1])
        count = max(2, int(round(rate * duration)))
        cpu0 = time.process_time()
        t0 = time.perf_counter()
        last = t0
        for i in range(count):
            delay = t0 + i / rate - time.perf_counter()
            if delay > 0.0:
                time.sleep(delay)
            msg = batches[seq % PREBUILT]
            msg.batch_seq = seq
            msg.lab_time_start_s = seq * span
            msg.lab_time_end_s = (seq + 1) * span
            last = time.perf_counter()
            publisher.publish(msg)
            seq += 1
        wall = time.perf_counter() - t0
        print(json.dumps({'sent': count, 'last_seq': seq - 1, 'wall_s': wall,
                          'achieved_per_s': (count - 1) / (last - t0),
                          'cpu_share': (time.process_time() - cpu0) / wall}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


# ------------------------------------------------------------------------- the benchmark side
class Diagnostics:
    """The estimator's ``/diagnostics`` messages, each with the CPU times at its arrival."""

    def __init__(self, node):
        self.entries = []
        self.pids = {}
        self.sub = node.create_subscription(DiagnosticArray, '/diagnostics', self._on_msg,
                                            DEFAULT_QOS)

    def _on_msg(self, msg):
        if not msg.status or msg.status[0].name != ESTIMATOR_NAME:
            return
        cpu = {}
        for role, pid in self.pids.items():
            try:
                cpu[role] = cpu_seconds(pid)
            except OSError:
                cpu[role] = math.nan
        values = {kv.key: kv.value for kv in msg.status[0].values}
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.entries.append({'stamp_s': stamp, 'arrival_s': time.monotonic(), 'cpu': cpu,
                             'values': values})


def interval(first, second):
    """Return the rates and CPU shares between two diagnostics entries."""
    def delta(key):
        return int(second['values'][key]) - int(first['values'][key])
    dt = second['stamp_s'] - first['stamp_s']
    wall = second['arrival_s'] - first['arrival_s']
    used, lost = delta('batches'), delta('lost_batches')
    out = {'interval_s': round(dt, 4), 'used': used, 'lost': lost, 'gaps': delta('gaps'),
           'rejected': delta('rejected'), 'used_per_s': used / dt, 'lost_per_s': lost / dt,
           'received_or_lost_per_s': (used + lost + delta('rejected')) / dt}
    for role in second['cpu']:
        out[f'{role}_cpu_share'] = (second['cpu'][role] - first['cpu'].get(role, math.nan)) / wall
    return out


class Bench:
    """The benchmark process: a node with the diagnostics subscription and helpers."""

    def __init__(self):
        rclpy.init()
        self.node = rclpy.create_node('nv_bench_estimator_node')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.diagnostics = Diagnostics(self.node)
        self.params = self.node.create_client(SetParameters,
                                              f'{ESTIMATOR_NAME}/set_parameters')
        self.children = Children()
        #: Batches the estimator had counted (used, lost, rejected) before the feed began.
        self.accounted_offset = 0

    def spin_until(self, condition, timeout, what):
        """Spin until ``condition()``; raise after ``timeout`` seconds."""
        spin_until(self.executor, condition, timeout, what)

    def wait_diagnostics(self, count, timeout=30.0):
        """Spin until ``count`` more estimator diagnostics arrived; return the last entry."""
        target = len(self.diagnostics.entries) + count
        self.spin_until(lambda: len(self.diagnostics.entries) >= target, timeout,
                        f'{count} estimator diagnostics')
        return self.diagnostics.entries[-1]

    def start(self, role, argv, log):
        """Start a child process (its output in ``log``) and watch its CPU time."""
        feed = role == 'feed'
        process = self.children.start(
            argv, log, stdin=subprocess.PIPE if feed else subprocess.DEVNULL,
            stdout=subprocess.PIPE if feed else log, text=True)
        self.diagnostics.pids[role] = process.pid
        return process

    def set_parameters(self, **values):
        """Set estimator parameters (a filter parameter restarts the filter from its prior)."""
        self.spin_until(lambda: self.params.service_is_ready(), 30.0, 'set_parameters')
        request = SetParameters.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
        future = self.params.call_async(request)
        self.spin_until(future.done, 30.0, 'the set_parameters response')
        for result in future.result().results:
            if not result.successful:
                raise RuntimeError(f'set_parameters failed: {result.reason}')

    def restart_filter(self, period):
        """Set ``publish_period_s`` and start the filter again from its prior."""
        self.set_parameters(publish_period_s=float(period), prior_low_k=PRIOR_K[0])

    def close(self):
        """Stop the children (by their own ids) and the node."""
        self.children.close()
        self.node.destroy_node()
        rclpy.shutdown()


def sanity(entry):
    """Return the estimator's last reported mean and std [K] (it converged?)."""
    values = entry['values']
    return {'mean_k': float(values.get('mean_k', 'nan')),
            'std_k': float(values.get('std_k', 'nan'))}


def part_a(bench, log):
    """Run (a), backend at time_scale 0 -> estimator; return one record per configuration."""
    _common.header('(a) sim_backend (time_scale 0) -> estimator: batches/s used, lost, CPU')
    backend = bench.start('backend', [executable_path('nv_sim_backend', 'nv-sim-backend'),
                                      '--ros-args', *BACKEND_ARGS], log)
    publisher = bench.node.create_publisher(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
    bench.spin_until(lambda: publisher.get_subscription_count() >= 1, 60.0, 'the backend')
    records = []
    first_config = True
    for shots in SHOTS_A:
        program = bench_program(shots)
        natural = natural_rate(program)
        publisher.publish(program_to_msg(program, program_id=f'bench/ramsey-{shots}'))
        for period in PERIODS_S:
            bench.restart_filter(period)
            # The first configuration also warms up the pipeline (a backend just started).
            bench.wait_diagnostics(WARMUP_INTERVALS + first_config * PIPELINE_WARMUP_INTERVALS)
            first_config = False
            first = len(bench.diagnostics.entries) - 1
            bench.wait_diagnostics(RUNS_A * RUN_INTERVALS)
            entries = bench.diagnostics.entries[first:]
            runs = [interval(entries[i], entries[i + RUN_INTERVALS])
                    for i in range(0, RUNS_A * RUN_INTERVALS, RUN_INTERVALS)]
            median = {key: statistics.median(run[key] for run in runs)
                      for key in runs[0] if key.endswith(('_per_s', '_share'))}
            record = {'shots': shots, 'publish_period_s': period,
                      'lab_s_per_batch': shots * program.cycle_time_s,
                      'natural_per_s': natural, 'runs': runs, 'median': median,
                      'used_over_natural': median['used_per_s'] / natural,
                      'last_estimate': sanity(entries[-1])}
            records.append(record)
            print(f'  shots {shots:>6}, period {period:<5g} s: used '
                  f'{median["used_per_s"]:7.1f}/s ({record["used_over_natural"]:5.2f}x the '
                  f'natural {natural:g}/s), lost {median["lost_per_s"]:7.1f}/s, CPU '
                  f'estimator {median["estimator_cpu_share"]:.2f} backend '
                  f'{median["backend_cpu_share"]:.2f}; T = '
                  f'{record["last_estimate"]["mean_k"]:.4f} +- '
                  f'{record["last_estimate"]["std_k"]:.2g} K', flush=True)
    backend.terminate()
    backend.wait(timeout=10)
    bench.diagnostics.pids.pop('backend')
    bench.node.destroy_publisher(publisher)
    return records


class Feed:
    """The feed process, commanded through its stdin; replies read by a thread."""

    def __init__(self, bench, log):
        self.bench = bench
        self.process = bench.start('feed', [sys.executable, os.path.abspath(__file__),
                                            '--feed', str(SHOTS_B)], log)
        self.replies = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        self.reply(90.0)

    def _read(self):
        for line in self.process.stdout:
            self.replies.put(line.strip())

    def reply(self, timeout):
        """Spin the bench until the feed answers; return the answer."""
        box = []

        def ready():
            try:
                box.append(self.replies.get_nowait())
            except queue.Empty:
                return False
            return True
        self.bench.spin_until(ready, timeout, 'the feed')
        return box[0]

    def send(self, rate, duration):
        """Publish at ``rate`` for ``duration`` s; return the feed's report."""
        self.process.stdin.write(f'{rate} {duration}\n')
        self.process.stdin.flush()
        return json.loads(self.reply(duration + 60.0))

    def close(self):
        """Tell the feed to end."""
        self.process.stdin.write('quit\n')
        self.process.stdin.flush()


def rate_step(bench, feed, rate):
    """Feed at ``rate`` for one step of (b); return its record once all is accounted."""
    entries = bench.diagnostics.entries
    start = len(entries)
    base = entries[-1]
    report = feed.send(rate, STEP_S)
    inside = entries[start:]          # diagnostics that arrived during the step
    # Wait until every batch sent is used, lost or rejected (the estimator drained).
    target = report['last_seq'] + 1

    def accounted(entry):
        values = entry['values']
        return (int(values['batches']) + int(values['lost_batches'])
                + int(values['rejected'])) >= target + bench.accounted_offset
    deadline = time.monotonic() + 15.0
    while not accounted(entries[-1]) and time.monotonic() < deadline:
        bench.wait_diagnostics(1)
    total = interval(base, entries[-1])
    during = (interval(inside[0], inside[-1]) if len(inside) >= 2 else None)
    keep_up = (during['used_per_s'] / report['achieved_per_s'] if during else math.nan)
    sustained = (total['lost'] == 0 and accounted(entries[-1])
                 and report['achieved_per_s'] >= KEEP_UP * rate
                 and (during is None or keep_up >= KEEP_UP))
    return {'rate_per_s': rate, 'feed': report, 'lost': total['lost'],
            'used': total['used'], 'used_over_sent_during': keep_up,
            'estimator_cpu_share_during': during['estimator_cpu_share'] if during else None,
            'feed_cpu_share': report['cpu_share'], 'sustained': bool(sustained)}


def part_b(bench, log, start_rates):
    """Run (b), the paced feed; return the largest sustained rate per publish_period_s."""
    _common.header(f'(b) paced feed ({SHOTS_B} shots per batch) -> estimator: the largest '
                   'rate without loss')
    program = bench_program(SHOTS_B)
    natural = natural_rate(program)
    feed = Feed(bench, log)
    records = []
    # The estimator's counters include (a)'s batches: wait until its queue is drained (the
    # count stays put over one interval); the feed's batch_seq starts at 0.
    previous, last = None, bench.wait_diagnostics(1)['values']
    while previous is None or previous['batches'] != last['batches']:
        previous, last = last, bench.wait_diagnostics(1)['values']
    bench.accounted_offset = (int(last['batches']) + int(last['lost_batches'])
                              + int(last['rejected']))
    try:
        for period in PERIODS_S:
            bench.restart_filter(period)
            steps = []
            good, bad, bisections = None, None, 0
            # From the rate of (a) (a loaded machine depresses it), at least MIN_START_PER_S
            # and the previous period's result (a longer period publishes less).
            rate = max(START_FRACTION * start_rates[period], MIN_START_PER_S,
                       START_FRACTION * max((r['largest_sustained_per_s'] for r in records),
                                            default=0.0))
            while len(steps) < MAX_STEPS:
                step = rate_step(bench, feed, round(rate, 1))
                steps.append(step)
                print(f'  period {period:<5g} s: {step["rate_per_s"]:7.1f}/s sent '
                      f'(achieved {step["feed"]["achieved_per_s"]:7.1f}), lost '
                      f'{step["lost"]:4d}, used/sent {step["used_over_sent_during"]:.3f}, '
                      f'CPU estimator {step["estimator_cpu_share_during"] or math.nan:.2f} '
                      f'feed {step["feed_cpu_share"]:.2f}: '
                      f'{"sustained" if step["sustained"] else "NOT sustained"}', flush=True)
                if step['sustained']:
                    good = rate if good is None else max(good, rate)
                else:
                    bad = rate if bad is None else min(bad, rate)
                if bad is None:
                    rate *= LADDER
                elif good is None:
                    rate /= LADDER
                elif bisections < BISECTIONS:
                    rate = math.sqrt(good * bad)
                    bisections += 1
                else:
                    break
            best = max((s['rate_per_s'] for s in steps if s['sustained']), default=0.0)
            record = {'publish_period_s': period, 'shots': SHOTS_B,
                      'lab_s_per_batch': SHOTS_B * program.cycle_time_s,
                      'natural_per_s': natural, 'steps': steps,
                      'largest_sustained_per_s': best,
                      'first_failed_per_s': min((s['rate_per_s'] for s in steps
                                                 if not s['sustained'] and
                                                 s['rate_per_s'] > best), default=None),
                      'sustained_over_natural': best / natural,
                      'last_estimate': sanity(bench.diagnostics.entries[-1])}
            records.append(record)
            print(f'  period {period:<5g} s: largest sustained {best:.1f} batches/s = '
                  f'{best / natural:.2f}x the natural {natural:g}/s', flush=True)
    finally:
        feed.close()
    return records


def main():
    """Run the benchmark and write its JSON."""
    _common.header('(j) estimator node: the largest batch rate it sustains')
    os.environ['ROS_DOMAIN_ID'] = DOMAIN_ID
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    t_start = time.monotonic()
    bench = Bench()
    log = tempfile.NamedTemporaryFile('w+', prefix='bench_estimator_node_', suffix='.log',
                                      delete=False)
    try:
        bench.start('estimator', [executable_path('nv_estimator', 'nv-estimator'), '--ros-args',
                                  *ESTIMATOR_ARGS], log)
        bench.wait_diagnostics(1, timeout=60.0)
        records_a = part_a(bench, log)
        start_rates = {period: statistics.median(
            r['median']['used_per_s'] for r in records_a if r['publish_period_s'] == period)
            for period in PERIODS_S}
        records_b = part_b(bench, log, start_rates)
    except Exception:
        log.flush()
        print(f"the children's output: {log.name}", file=sys.stderr)
        raise
    finally:
        bench.close()
        log.close()
    os.unlink(log.name)
    elapsed = time.monotonic() - t_start
    print('\nsummary (rates in batches/s; x = over the natural rate 1 / (shots x t_cyc)):')
    for r in records_a:
        m = r['median']
        print(f'  (a) shots {r["shots"]:>6}, period {r["publish_period_s"]:<5g} s: used '
              f'{m["used_per_s"]:7.1f} ({r["used_over_natural"]:5.2f}x), lost '
              f'{m["lost_per_s"]:7.1f}, CPU estimator {m["estimator_cpu_share"]:.2f} backend '
              f'{m["backend_cpu_share"]:.2f}')
    for r in records_b:
        print(f'  (b) shots {r["shots"]:>6}, period {r["publish_period_s"]:<5g} s: largest '
              f'sustained {r["largest_sustained_per_s"]:7.1f} '
              f'({r["sustained_over_natural"]:5.2f}x), first failed '
              f'{r["first_failed_per_s"]}')
    print(f'elapsed {elapsed:.0f} s')
    _common.write_json('bench_estimator_node', {
        'program': f'optimize_readout_phase(ramsey({TAU_S}, 0.0)), t_cyc 2.5 us',
        'true_k': TRUE_K, 'prior_k': PRIOR_K, 'domain_id': DOMAIN_ID,
        'backend_args': BACKEND_ARGS, 'estimator_args': ESTIMATOR_ARGS,
        'a': {'warmup_intervals': WARMUP_INTERVALS,
              'pipeline_warmup_intervals': PIPELINE_WARMUP_INTERVALS, 'runs': RUNS_A,
              'run_intervals': RUN_INTERVALS, 'statistic': f'median of {RUNS_A} runs of '
              f'{RUN_INTERVALS} diagnostics intervals after a warm-up of {WARMUP_INTERVALS}',
              'configurations': records_a},
        'b': {'step_s': STEP_S, 'start_fraction': START_FRACTION,
              'min_start_per_s': MIN_START_PER_S, 'ladder': LADDER,
              'bisections': BISECTIONS, 'keep_up': KEEP_UP, 'configurations': records_b},
        'elapsed_s': elapsed})


if __name__ == '__main__':
    if len(sys.argv) == 3 and sys.argv[1] == '--feed':
        sys.exit(feed_main(int(sys.argv[2])))
    main()
