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
(l) Sequencer retune latency: an estimate's arrival -> the retuned program's publication.

Needs the built workspace: run after ``source scripts/env.sh`` (rclpy, the ``nv_*`` packages
and the ``sequencer`` executable from ``ros_ws/install``, started where ``ros2 run`` finds it);
not part of ``run_all.py``. The sequencer runs as a real process in DDS domain 123
(``ROS_DOMAIN_ID``, override with ``NV_BENCH_DOMAIN``), discovery limited to localhost, with
``protocol:=qsp depth:=10 localise:=false min_retune_interval_s:=0.0``: the loop starts on
the d = 10 target at 305 K (tracking) and is not rate-limited.

A probe node in this process publishes ``TemperatureEstimate`` messages on ``/nv/estimate``
(``RESULTS_QOS``) and subscribes ``/nv/program`` (``PROGRAM_SUBSCRIPTION_QOS``). Every
estimate is unimodal (``modes`` 1, ``main_mode_probability`` 1, credible interval mean +-
``HALF_WIDTH_K``), its mean a walk of steps of ``STEP_K`` + U(0, ``JITTER_K``) K in a random
direction, reflected into 305 +- ``SPAN_K`` K: every step exceeds the retune threshold
(0.1 x the fringe window of the d = 10 target, ~0.012 K) and stays well inside the window
(~0.116 K wide), so every estimate triggers one retune; the jitter makes every working point
new (no fringe-window cache hit, as with real estimates). One estimate at a time: the next is
sent once the program retuned at its mean has arrived (or after ``TIMEOUT_S``). Latency =
``time.perf_counter`` just before ``publish`` of the estimate -> ``time.perf_counter`` in the
program callback of the probe (DDS both ways, the node's executor and callback included).
``WARMUP`` estimates, then ``SAMPLES``; median, p90, p99, max.

To split that time, the same estimates (the same walk, same seed) are passed in this process
to the node's decision path: a ``LoopController`` with the node's config
(``nv_sequencer.sequencer_node.build_target`` of the same parameter values, started with
``start_tracking``), timing ``on_estimate``, ``nv_core.simulation.apply_limits`` (the node's
check before every publication) and ``nv_bridge.to_msg.program_to_msg`` per estimate;
and, on its own, the part of ``on_estimate`` that dominates it: ``fringe_window_k`` of the
running program (new at every retune, so never cached; computed at the next estimate). The
cost of ``auto`` (``nv_core.library.choose_protocol``) is benchmark (k), ``bench_auto.py``;
it is paid at a (re)configuration, not per retune (a retune rebuilds the chosen program at
the new working point). Results go to
``bench/results/bench_sequencer_latency.json``.
"""

import _common
from _ros import Children, executable_path, spin_until

import os  # noqa: I100, I202
import statistics
import sys
import tempfile
import time

import numpy as np
from nv_bridge.qos import PROGRAM_SUBSCRIPTION_QOS, RESULTS_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core.closed_loop import fringe_window_k, LoopConfig, LoopController
from nv_core.simulation import apply_limits
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_msgs_py.msg import TemperatureEstimate
from nv_sequencer.sequencer_node import backend_limits, build_target, PARAMETERS
import rclpy
from rclpy.executors import SingleThreadedExecutor

DOMAIN_ID = os.environ.get('NV_BENCH_DOMAIN', '123')
CENTRE_K = 305.0
#: The walk of the estimate's mean: step + U(0, jitter) K, random sign, reflected into
#: CENTRE_K +- SPAN_K.
STEP_K = 0.03
JITTER_K = 0.005
SPAN_K = 0.3
HALF_WIDTH_K = 0.01
SEED = 11
WARMUP = 30
SAMPLES = 2000
#: Wait for the retuned program at most this long [s] per estimate.
TIMEOUT_S = 5.0
#: Runs of the in-process split (median over the runs per estimate, then over estimates).
SPLIT_RUNS = 3
SEQUENCER_ARGS = ['-p', 'protocol:=qsp', '-p', 'depth:=10', '-p', 'localise:=false',
                  '-p', 'min_retune_interval_s:=0.0']
OVERRIDES = {'protocol': 'qsp', 'depth': 10, 'localise': False, 'min_retune_interval_s': 0.0}


def walk(count, seed=SEED):
    """Return ``count`` estimate means [K]: the reflected walk of the module docstring."""
    rng = np.random.default_rng(seed)
    means = []
    mean = CENTRE_K
    for _ in range(count):
        step = (STEP_K + JITTER_K * rng.random()) * (1.0 if rng.random() < 0.5 else -1.0)
        if abs(mean + step - CENTRE_K) > SPAN_K:
            step = -step
        mean += step
        means.append(mean)
    return means


def estimate_msg(mean):
    """Return a unimodal ``TemperatureEstimate`` at ``mean`` [K], credible mean +- 0.01 K."""
    msg = TemperatureEstimate()
    msg.header.frame_id = 'nv'
    msg.mean_k = float(mean)
    msg.std_k = HALF_WIDTH_K / 2.0
    msg.mode_k = float(mean)
    msg.modes = 1
    msg.main_mode_probability = 1.0
    msg.credible_level = 0.95
    msg.credible_low_k = float(mean) - HALF_WIDTH_K
    msg.credible_high_k = float(mean) + HALF_WIDTH_K
    msg.shots_used = 1000
    msg.lab_time_used_s = 1e-3
    return msg


def quantiles(values):
    """Return median, p90, p99, max and mean of ``values`` [s] in ms."""
    arr = np.asarray(values, dtype=float) * 1e3
    return {'n': int(arr.size), 'median_ms': float(np.median(arr)),
            'p90_ms': float(np.percentile(arr, 90)), 'p99_ms': float(np.percentile(arr, 99)),
            'max_ms': float(arr.max()), 'mean_ms': float(arr.mean()),
            'over_10_ms': int(np.count_nonzero(arr > 10.0))}


def fmt(stats):
    """Format :func:`quantiles` output on one line."""
    return (f'median {stats["median_ms"]:.3f} ms, p90 {stats["p90_ms"]:.3f}, p99 '
            f'{stats["p99_ms"]:.3f}, max {stats["max_ms"]:.3f} (n = {stats["n"]}, '
            f'{stats["over_10_ms"]} > 10 ms)')


class Probe:
    """The benchmark's node: publishes estimates, times the programs that answer them."""

    def __init__(self):
        rclpy.init()
        self.node = rclpy.create_node('nv_bench_sequencer_probe')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.programs = []                 # (perf_counter at arrival, message)
        self.pub = self.node.create_publisher(TemperatureEstimate, '/nv/estimate',
                                              RESULTS_QOS)
        self.sub = self.node.create_subscription(PulseProgramMsg, '/nv/program',
                                                 self._on_program, PROGRAM_SUBSCRIPTION_QOS)
        self.children = Children()

    def _on_program(self, msg):
        self.programs.append((time.perf_counter(), msg))

    def spin_until(self, condition, timeout):
        """Spin until ``condition()``; return False after ``timeout`` seconds."""
        return spin_until(self.executor, condition, timeout, period=0.001)

    def start(self, argv, log):
        """Start a child process (its output in ``log``)."""
        return self.children.start(argv, log)

    def send(self, mean):
        """Publish one estimate; return (latency [s] or None after the timeout, the program)."""
        count = len(self.programs)
        msg = estimate_msg(mean)

        def answered():
            return len(self.programs) > count and abs(
                self.programs[-1][1].operating_temperature_k - mean) < 1e-9
        t0 = time.perf_counter()
        self.pub.publish(msg)
        if not self.spin_until(answered, TIMEOUT_S):
            return None, None
        t1, program = self.programs[-1]
        return t1 - t0, program

    def close(self):
        """Stop the children (by their own ids) and the node."""
        self.children.close()
        self.node.destroy_node()
        rclpy.shutdown()


def end_to_end(means, log):
    """Run the sequencer process and the probe; return the latencies [s] and a record."""
    _common.header('(l) end to end: estimate published -> retuned program received')
    probe = Probe()
    try:
        sequencer = probe.start([executable_path('nv_sequencer', 'nv-sequencer'), '--ros-args',
                                 *SEQUENCER_ARGS], log)
        if not probe.spin_until(lambda: probe.programs and probe.pub.get_subscription_count()
                                >= 1, 60.0):
            raise RuntimeError('no latched program / no estimate subscriber from the '
                               'sequencer within 60 s')
        first = probe.programs[-1][1]
        print(f'  start program {first.program_id}: {first.protocol} d = {first.depth}, '
              f'working point {first.operating_temperature_k:.4f} K', flush=True)
        if first.protocol != 'qsp' or first.depth != 10:
            raise RuntimeError(f'unexpected start program {first.program_id}')
        latencies, timeouts, ids = [], 0, []
        wall0 = time.monotonic()
        for i, mean in enumerate(means):
            latency, program = probe.send(mean)
            if latency is None:
                timeouts += 1
                print(f'  estimate {i} at {mean:.4f} K: no program within {TIMEOUT_S} s',
                      flush=True)
                continue
            ids.append(program.program_id)
            if i >= WARMUP:
                latencies.append(latency)
        wall = time.monotonic() - wall0
        alive = sequencer.poll() is None
    finally:
        probe.close()
    if timeouts or not alive:
        raise RuntimeError(f'{timeouts} estimates without a program; sequencer alive {alive}')
    if len(set(ids)) != len(ids) or not all(i.startswith('retune/') for i in ids):
        raise RuntimeError('a program was repeated or was no retune')
    return latencies, {'estimates': len(means), 'timeouts': timeouts, 'wall_s': wall,
                       'first_program_id': ids[0], 'last_program_id': ids[-1]}


def in_process(means):
    """Time the node's decision path for ``means`` in this process; return per-part stats."""
    _common.header('(l) in process: LoopController.on_estimate + apply_limits + '
                   'program_to_msg')
    values = {name: spec.default for name, spec in PARAMETERS.items()}
    values.update(OVERRIDES)
    target, text = build_target(values)
    limits = backend_limits(values)
    print(f'  target: {text}')
    msgs = [estimate_msg(m) for m in means]
    parts = {'on_estimate': [], 'apply_limits': [], 'program_to_msg': [], 'total': [],
             'fringe_window_k': []}
    runs = []
    for _ in range(SPLIT_RUNS):
        config = LoopConfig(target, retune_fraction=values['retune_fraction'],
                            min_retune_interval_s=values['min_retune_interval_s'],
                            search_low_k=values['search_low_k'],
                            search_high_k=values['search_high_k'])
        controller = LoopController(config)
        controller.start_tracking(time.monotonic())
        run = {key: [] for key in parts}
        for i, msg in enumerate(msgs):
            t0 = time.perf_counter()
            program = controller.on_estimate(msg, time.monotonic())
            t1 = time.perf_counter()
            apply_limits(program, limits)
            t2 = time.perf_counter()
            program_to_msg(program, program_id=f'retune/{i}')
            t3 = time.perf_counter()
            # Part of on_estimate: the window of the running program (new at every retune,
            # so a cache miss), computed at the next estimate; timed here on its own.
            fringe_window_k(program, config.params)
            t4 = time.perf_counter()
            if program is None or controller.state != 'tracking':
                raise RuntimeError(f'estimate {i}: no retune ({controller.reason})')
            if i >= WARMUP:
                run['on_estimate'].append(t1 - t0)
                run['apply_limits'].append(t2 - t1)
                run['program_to_msg'].append(t3 - t2)
                run['total'].append(t3 - t0)
                run['fringe_window_k'].append(t4 - t3)
        runs.append(run)
    for key in parts:
        parts[key] = [statistics.median(run[key][i] for run in runs)
                      for i in range(len(runs[0][key]))]
    return parts, text


def main():
    """Run the benchmark and write its JSON."""
    _common.header('(l) sequencer retune latency')
    os.environ['ROS_DOMAIN_ID'] = DOMAIN_ID
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    t_start = time.monotonic()
    means = walk(WARMUP + SAMPLES)
    log = tempfile.NamedTemporaryFile('w+', prefix='bench_sequencer_latency_', suffix='.log',
                                      delete=False)
    try:
        latencies, record = end_to_end(means, log)
    except Exception:
        log.flush()
        print(f"the sequencer's output: {log.name}", file=sys.stderr)
        raise
    finally:
        log.close()
    os.unlink(log.name)
    e2e = quantiles(latencies)
    print(f'  end to end: {fmt(e2e)}; {record["estimates"]} estimates in '
          f'{record["wall_s"]:.1f} s', flush=True)
    parts, target_text = in_process(means)
    split = {key: quantiles(values) for key, values in parts.items()}
    for key, stats in split.items():
        print(f'  {key:>15}: {fmt(stats)}')
    rest = e2e['median_ms'] - split['total']['median_ms']
    print(f'  median end to end - median in process = {rest:.3f} ms (DDS both ways, '
          'executors, message (de)serialisation, estimate parsing)')
    elapsed = time.monotonic() - t_start
    print(f'elapsed {elapsed:.0f} s')
    _common.write_json('bench_sequencer_latency', {
        'domain_id': DOMAIN_ID, 'sequencer_args': SEQUENCER_ARGS, 'target': target_text,
        'walk': {'centre_k': CENTRE_K, 'step_k': STEP_K, 'jitter_k': JITTER_K,
                 'span_k': SPAN_K, 'credible_half_width_k': HALF_WIDTH_K, 'seed': SEED},
        'warmup': WARMUP, 'samples': SAMPLES, 'timeout_s': TIMEOUT_S,
        'statistic': f'quantiles over {SAMPLES} estimates after {WARMUP} warm-up ones; '
                     f'in process: per estimate the median of {SPLIT_RUNS} runs',
        'end_to_end': {**e2e, **record},
        'in_process': split,
        'median_rest_ms': rest,
        'auto_cost': 'see (k), bench_auto.py / results/bench_auto.json (paid at a '
                     'reconfiguration, not per retune)',
        'elapsed_s': elapsed})


if __name__ == '__main__':
    main()
