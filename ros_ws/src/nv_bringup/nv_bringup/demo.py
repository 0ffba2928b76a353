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
The closed-loop thermometry demo (``nv-demo``, ``make demo``) and its comparison run.

**The scenario** (``nv-demo``; ``config/demo.yaml``): the suite (sequencer, simulated backend,
estimator, recorder; :mod:`nv_bringup.supervisor`) runs in one namespace with the demo's
parameter file after ``nv_suite.yaml``. The true temperature follows the backend's
``trajectory_waypoints``: 0.5 K below the programmed working point, a hold while the loop
localises the fringe, a ramp through the hydrogel transition (T_c = 305.15 K), a hold, a step.
The estimator's drift is set to :func:`nv_core.inference.recommended_drift_k2_per_s` of the
steepest segment and the target program's information rate. A status line
(:mod:`nv_bringup.status`) shows lab time, estimate +- sigma, truth, eta_T and program while
it runs. At the end the replay report is made by the installed ``nv-replay report`` (a
subprocess: this package does not import the estimator's), and a section *End-to-end check*
is appended to its ``summary.md``: in every hold of the trajectory, the eta_T measured from
the posterior (below) beside the model's (:func:`nv_core.comparison.predict` of the programs
run, at the truth), the coverage of the 95 % interval, and where the report is.

Measured eta_T. The filter's variance follows v_i = 1 / (1 / (v_{i-1} + 2 D dt_i) + J_i) per
batch (diffusion 2 D dt, then the batch's observed information J_i), so over a window of
estimates J = sum_i [1 / v_i - 1 / (v_{i-1} + 2 D dt_i)] and the measured information rate is
J / (lab time); eta_T = 1 / sqrt(rate). With D = 0 (the comparison run) it is the precision
growth (1 / v_end - 1 / v_start) / t of :func:`nv_core.comparison.measured_rate`.

With ``--live`` the suite also runs the live view (``nv-live``): the Foxglove app shows the
run while it happens (*Open connection* -> *Foxglove WebSocket* -> ``ws://127.0.0.1:8765``,
the layout ``nv_recording/foxglove/nv_thermometry.json``), as it shows the recording after.

**The comparison run** (``nv-demo --compare``; ``config/compare.yaml``): for each setting of
:data:`nv_core.comparison.SETTINGS` a suite run at 305 K, without drift, with the setting's
timing and the backend's ``time_scale`` set so that batches come at ~80 per wall second; the
loop localises, then the sequencer's target is switched (parameters set atomically) between
the Ramsey and the QSP program of the paper's rate optima, ``pairs`` times each, every segment
``segment_batches`` batches (equal lab time). Per segment the measured rate; per setting the
gain (mean QSP rate over mean Ramsey rate = var_Ramsey / var_QSP at equal lab time) with its
standard error from the spread of the segments, beside the paper's G_rate and the model's
photon-counting gain; eta_T of each program beside its prediction. JSON on stdout
(``--json FILE`` writes it too).
"""

import argparse
import datetime
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import threading
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

from ament_index_python.packages import get_package_prefix
import numpy as np
from nv_bringup import suite
from nv_bringup.status import StatusNode, StatusPrinter
from nv_bringup.supervisor import add_compose_option, add_live_options, default_echo, \
    live_option_error, suite_commands, Supervisor
from nv_core import comparison
from nv_core.inference import recommended_drift_k2_per_s
from nv_core.library import build_program, choose_protocol
from nv_core.parameters import DEFAULT_OVERHEAD_S, DEFAULT_T_P_S, T_TARGET_K
import yaml

#: The scenario's and the comparison's parameter files (refs in the share directory).
DEMO_PARAMS = 'nv_bringup/config/demo.yaml'
#: The scenario's extra file per backend other than the simulated one (after DEMO_PARAMS).
BACKEND_PARAMS = {'pulse_streamer': 'nv_bringup/config/demo_pulse_streamer.yaml'}
COMPARE_PARAMS = 'nv_bringup/config/compare.yaml'
#: Exit codes: 0 ok, 1 a node died / the report failed / the loop did not track, 2 usage.
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


# ============================================================================ helpers
def read_section(path: Path, node: str) -> Dict[str, Any]:
    """Return the ``ros__parameters`` of ``/**/<node>`` in the parameter file ``path``."""
    data = yaml.safe_load(Path(path).read_text(encoding='utf-8')) or {}
    for key, value in data.items():
        if key.split('/')[-1] == node and isinstance(value, dict):
            return dict(value.get('ros__parameters') or {})
    return {}


def waypoint_pairs(flat: Sequence[float]) -> List[Tuple[float, float]]:
    """Return the (t, T) pairs of a flat ``trajectory_waypoints`` list."""
    flat = [float(v) for v in flat]
    return list(zip(flat[0::2], flat[1::2]))


def steepest_slope_k_per_s(points: Sequence[Tuple[float, float]]) -> float:
    """Return the largest |dT/dt| of the ramps between waypoints (steps excluded) [K/s]."""
    slopes = [abs(t1v - t0v) / (t1 - t0) for (t0, t0v), (t1, t1v) in zip(points, points[1:])
              if t1 > t0]
    return max(slopes, default=0.0)


def holds(points: Sequence[Tuple[float, float]], end_s: float,
          settle_s: float) -> List[Tuple[float, float, float]]:
    """Return the (start, end, T) lab windows where the truth is constant, after ``settle_s``."""
    edges = [(-math.inf, points[0][1])] + list(points) + [(math.inf, points[-1][1])]
    windows = []
    for (t0, v0), (t1, v1) in zip(edges, edges[1:]):
        if v0 == v1 and t1 > t0:
            start, stop = max(t0, 0.0) + settle_s, min(t1, end_s)
            if stop > start:
                windows.append((start, stop, v0))
    return windows


def information_rate(rows: Sequence[Dict[str, Any]], drift_k2_per_s: float) -> Optional[float]:
    """
    Return the information rate [1/(K^2 s)] measured from consecutive estimates (module doc).

    ``rows``: estimates (``lab_s``, ``std_k``) in order; None for fewer than two.
    """
    if len(rows) < 2:
        return None
    info = 0.0
    for prev, row in zip(rows, rows[1:]):
        dt = row['lab_s'] - prev['lab_s']
        info += 1.0 / row['std_k'] ** 2 - 1.0 / (prev['std_k'] ** 2 + 2.0 * drift_k2_per_s * dt)
    span = rows[-1]['lab_s'] - rows[0]['lab_s']
    return info / span if span > 0.0 else None


def tracking_run(rows: Sequence[Dict[str, Any]], program_id) -> List[Dict[str, Any]]:
    """
    Return the longest run of consecutive tracking estimates of ``rows``.

    A run breaks at an estimate of a localisation stage (``program_id`` of its hash starts
    with ``stage``) and where the posterior widened (std up by more than half: a jump).
    """
    best: List[Dict[str, Any]] = []
    run: List[Dict[str, Any]] = []
    for row in rows:
        stage = program_id(row['content_hash']).startswith('stage')
        widened = bool(run) and row['std_k'] > 1.5 * run[-1]['std_k']
        if stage or widened:
            best = max(best, run, key=len)
            run = []
        if not stage:
            run.append(row)
    return max(best, run, key=len)


def truth_at(truths: Sequence[Dict[str, float]], lab_s: float) -> Optional[float]:
    """Return the truth of the latest batch midpoint at or before ``lab_s`` (None before)."""
    best = None
    for row in truths:
        if row['lab_s'] <= lab_s:
            best = row['temperature_k']
        else:
            break
    return best


def replay_executable() -> str:
    """Return the installed ``nv-replay`` (the estimator package's console script)."""
    return str(Path(get_package_prefix('nv_recording')) / 'lib' / 'nv_recording' / 'nv-replay')


class _Ros:
    """rclpy and a status node spun in a background thread."""

    def __init__(self, namespace: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        rclpy.init(args=[])
        self.node = StatusNode(namespace, name='nv_demo')
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self._rclpy.ok():
            self._executor.spin_once(timeout_sec=0.05)

    def set_parameters(self, node_name: str, values: Dict[str, Any],
                       timeout_s: float = 10.0) -> None:
        """Set ``values`` on ``node_name`` (relative to the namespace) in one atomic request."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, node_name)
        if not client.wait_for_services(timeout_sec=timeout_s):
            raise RuntimeError(f'{node_name}: parameter services not available')
        future = client.set_parameters_atomically(
            [Parameter(name, value=value) for name, value in values.items()])
        deadline = time.monotonic() + timeout_s
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        if not future.done():
            raise RuntimeError(f'{node_name}: no answer to set_parameters_atomically')
        result = future.result().result
        if not result.successful:
            raise RuntimeError(f'{node_name}: parameters refused: {result.reason}')

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown()


def _echo_with(printer: StatusPrinter, quiet: bool):
    def echo(prefix: str, line: str) -> None:
        if quiet and prefix != 'supervisor' and ('WARN' not in line and 'ERROR' not in line
                                                 and 'FATAL' not in line):
            return
        printer.clear()
        default_echo(prefix, line)
    return echo


# ============================================================================ scenario
def target_program(shots: int, sequencer: Optional[Dict[str, Any]] = None):
    """
    Return the demo's target: ``protocol: auto`` at the paper's timing (the default).

    ``sequencer`` (a backend file's sequencer section) may set ``t_p_s`` and a fixed target:
    ``protocol`` (not auto), ``depth``, ``t_over_t2star``, as the sequencer reads them.
    """
    sequencer = sequencer or {}
    t_p_s = float(sequencer.get('t_p_s', DEFAULT_T_P_S))
    protocol = sequencer.get('protocol', 'auto')
    if protocol == 'auto':
        return choose_protocol(DEFAULT_OVERHEAD_S, t_p_s, shots=shots).program
    return build_program(protocol, depth=sequencer.get('depth'), shots=shots, t_p_s=t_p_s,
                         t_over_t2star=sequencer.get('t_over_t2star'))


def scenario_settings(params_file: Path, lab_scale: float, time_scale: Optional[float],
                      shots: Optional[int] = None, lab_duration_s: Optional[float] = None,
                      backend_role: str = suite.SIM_BACKEND.role) -> Dict[str, Any]:
    """
    Return the scenario of ``params_file``: waypoints, durations, drift, overrides.

    The true temperature is the simulated backend's section of the file; with
    ``backend_role`` ``'pulse_streamer'`` it goes to the driver's simulated device instead
    (``simulated_trajectory_waypoints``, ``simulated_time_scale``), and the driver's file
    (:data:`BACKEND_PARAMS`) sets the sequencer's pulse length and target.
    """
    backend = read_section(params_file, 'nv_sim_backend')
    sequencer = read_section(params_file, 'nv_sequencer')
    own = read_section(params_file, 'nv_demo')
    target = {}
    if backend_role != suite.SIM_BACKEND.role:
        target = read_section(suite.params_file_path(BACKEND_PARAMS[backend_role]),
                              'nv_sequencer')
    points = [(t * lab_scale, v) for t, v in waypoint_pairs(backend['trajectory_waypoints'])]
    shots = int(sequencer.get('shots', 10000) if shots is None else shots)
    rate = comparison.predict(target_program(shots, target), T_TARGET_K).info_per_second_k2_s
    slope = steepest_slope_k_per_s(points)
    drift = recommended_drift_k2_per_s(slope, rate) if slope > 0.0 else 0.0
    scale = float(backend.get('time_scale', 1.0) if time_scale is None else time_scale)
    flat = [v for p in points for v in p]
    backend_overrides = ({'trajectory_waypoints': flat, 'time_scale': scale}
                         if backend_role == suite.SIM_BACKEND.role else
                         {'simulated_trajectory_waypoints': flat,
                          'simulated_time_scale': scale})
    duration = (float(own['lab_duration_s']) * lab_scale if lab_duration_s is None
                else lab_duration_s)
    return {'points': points, 'lab_duration_s': duration,
            'wall_timeout_s': float(own.get('wall_timeout_s', 600.0)), 'drift_k2_per_s': drift,
            'time_scale': scale, 'shots': shots, 'slope_k_per_s': slope,
            'backend': backend_role,
            'overrides': {backend_role: backend_overrides,
                          'estimator': {'drift_k2_per_s': drift},
                          'sequencer': {'shots': shots}}}


def check_scenario(node: StatusNode, settings: Dict[str, Any]) -> Dict[str, Any]:
    """Return the end-to-end figures of a scenario run (measured next to predicted)."""
    from nv_bridge.from_msg import program_from_msg

    estimates = list(node.estimates)
    truths = list(node.truths)
    drift = settings['drift_k2_per_s']
    inside = []
    for row in estimates:
        truth = truth_at(truths, row['lab_s'])
        if truth is not None:
            inside.append(row['low_k'] <= truth <= row['high_k'])
    windows = []
    cache: Dict[Tuple[str, float], float] = {}
    for start, stop, temp in holds(settings['points'], settings['lab_duration_s'],
                                   settle_s=10.0):
        rows = tracking_run([r for r in estimates if start <= r['lab_s'] <= stop],
                            node.program_id)
        measured = information_rate(rows, drift)
        # The model: each estimate's program's information rate, weighted by the lab time
        # since the estimate before (a check block's batches are shorter than the target's).
        predicted, weights = [], []
        for i, row in enumerate(rows):
            key = (row['content_hash'], temp)
            msg = node.program_msgs.get(row['content_hash'])
            if key not in cache and msg is not None:
                cache[key] = comparison.predict(program_from_msg(msg), temp).info_per_second_k2_s
            if key in cache and i > 0:
                predicted.append(cache[key])
                weights.append(max(row['lab_s'] - rows[i - 1]['lab_s'], 0.0))
        pred = (float(np.average(predicted, weights=weights))
                if predicted and sum(weights) > 0.0 else None)
        windows.append({
            'lab_start_s': start, 'lab_end_s': stop, 'truth_k': temp, 'estimates': len(rows),
            'eta_measured_k_sqrt_hz': (1.0 / math.sqrt(measured)
                                       if measured and measured > 0.0 else None),
            'eta_predicted_k_sqrt_hz': 1.0 / math.sqrt(pred) if pred else None,
            'programs': sorted({node.program_id(r['content_hash']) for r in rows})})
    for w in windows:
        m, p = w['eta_measured_k_sqrt_hz'], w['eta_predicted_k_sqrt_hz']
        w['eta_ratio'] = m / p if m and p else None
    errors = [abs(r['mean_k'] - t) / max(r['high_k'] - r['low_k'], 1e-12)
              for r in estimates for t in [truth_at(truths, r['lab_s'])] if t is not None]
    return {'estimates': len(estimates), 'truths': len(truths),
            'coverage': float(np.mean(inside)) if inside else None,
            'largest_error_in_interval_widths': max(errors) if errors else None,
            'drift_k2_per_s': drift, 'holds': windows}


def check_markdown(check: Dict[str, Any], report_dir: Path) -> str:
    """Return the *End-to-end check* section appended to the report's ``summary.md``."""
    def fmt(value, spec='.4g'):
        return '-' if value is None else format(value, spec)

    lines = ['', '## End-to-end check (nv-demo)', '',
             f'{check["estimates"]} estimates received live; coverage of the 95 % credible '
             f'interval {fmt(check["coverage"], ".3f")}; estimator drift D = '
             f'{check["drift_k2_per_s"]:.3g} K^2/s.', '',
             '| hold (lab s) | truth [K] | estimates | programs | eta_T measured '
             '[mK/sqrt(Hz)] | eta_T model [mK/sqrt(Hz)] | measured / model |',
             '|---|---|---|---|---|---|---|']
    for w in check['holds']:
        m, p = w['eta_measured_k_sqrt_hz'], w['eta_predicted_k_sqrt_hz']
        lines.append(f'| {w["lab_start_s"]:.1f}-{w["lab_end_s"]:.1f} | {w["truth_k"]:.3f} | '
                     f'{w["estimates"]} | {", ".join(w["programs"])} | '
                     f'{fmt(m and 1e3 * m)} | {fmt(p and 1e3 * p)} | {fmt(w["eta_ratio"])} |')
    lines += ['', 'eta_T measured: 1 / sqrt(J / t), J the information the posterior gained in '
              'the hold, sum of 1 / v_i - 1 / (v_(i-1) + 2 D dt_i) over consecutive estimates '
              "(the filter's diffusion removed); model: nv_core.comparison.predict "
              '(fisher_diagnostics, photon counting) of the programs run, at the truth. '
              'Localisation stages are left out.', '', f'Report directory: {report_dir}', '']
    return '\n'.join(lines)


def run_demo(args: argparse.Namespace) -> int:
    """Run the scenario, make the report; return the exit code."""
    params_file = Path(args.params_file) if args.params_file else suite.params_file_path(
        DEMO_PARAMS)
    settings = scenario_settings(params_file, args.lab_scale, args.time_scale, args.shots,
                                 args.lab_duration, args.backend)
    out = Path(args.out) if args.out else Path('recordings') / (
        'demo_' + datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ'))
    ns = args.namespace
    files = [params_file] + ([suite.params_file_path(BACKEND_PARAMS[args.backend])]
                             if args.backend in BACKEND_PARAMS else [])
    commands = suite_commands([ns], out, files, settings['overrides'], backend=args.backend,
                              live=args.live, live_port=args.live_port,
                              live_address=args.live_address, compose=args.compose)
    bag = suite.bag_directory(out, ns)
    report_dir = out / 'report'
    nodes = sum(len(suite.group_roles(name)) for name in commands)
    print(f'[demo] {nodes} nodes in {len(commands)} processes in /{suite.namespace_key(ns)} '
          f'(backend '
          f'{args.backend}); lab time '
          f'{settings["lab_duration_s"]:.0f} s at time_scale {settings["time_scale"]:g}; '
          f'truth through {settings["points"]}; recording to {bag}', flush=True)
    if args.live:
        port = suite.LIVE_PORT if args.live_port is None else args.live_port
        print(f'[demo] live view: in the Foxglove app, Open connection -> Foxglove WebSocket '
              f'-> ws://{args.live_address or "127.0.0.1"}:{port or "<port in its log>"}, '
              f'layout {suite.params_file_path("nv_recording/foxglove/nv_thermometry.json")}',
              flush=True)
    printer = StatusPrinter(period_s=args.status_period)
    ros = _Ros(ns)
    wall0 = time.monotonic()
    try:
        supervisor = Supervisor(commands, echo=_echo_with(printer, args.quiet))

        def done() -> bool:
            lab = ros.node.lab_time_s()
            return lab is not None and lab >= settings['lab_duration_s']

        code = supervisor.run(duration_s=settings['wall_timeout_s'], until=done,
                              tick=lambda: printer.show(ros.node.line()))
        printer.clear()
        print(f'[status] {ros.node.line()}', flush=True)
        check = check_scenario(ros.node, settings)
    finally:
        ros.close()
    wall_run = time.monotonic() - wall0
    if code != 0:
        print(f'[demo] the suite did not run cleanly ({supervisor.summary()})', flush=True)
        return EXIT_FAILED
    result = subprocess.run([replay_executable(), 'report', '--quiet', str(bag), '--out',
                             str(report_dir)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    if result.returncode != 0:
        print(f'[demo] nv-replay report failed: {result.stderr.strip()}', flush=True)
        return EXIT_FAILED
    summary = report_dir / 'summary.md'
    with summary.open('a', encoding='utf-8') as stream:
        stream.write(check_markdown(check, report_dir))
    (report_dir / 'demo_check.json').write_text(json.dumps(check, indent=2) + '\n',
                                                encoding='utf-8')
    print(f'[demo] run {wall_run:.1f} s wall, report {time.monotonic() - wall0 - wall_run:.1f} '
          f's; coverage {check["coverage"]}; eta_T measured / model per hold: '
          f'{[w["eta_ratio"] and round(w["eta_ratio"], 3) for w in check["holds"]]}',
          flush=True)
    print(f'[demo] report: {summary} (figures: {report_dir}/*.png)', flush=True)
    return EXIT_OK


# ============================================================================ comparison
def _segment_rate(rows: Sequence[Dict[str, Any]]) -> Optional[Tuple[float, float]]:
    # (rate, lab time) from the first and last estimate of a segment (no drift).
    if len(rows) < 2:
        return None
    lab = rows[-1]['lab_time_used_s'] - rows[0]['lab_time_used_s']
    if lab <= 0.0:
        return None
    return comparison.measured_rate(rows[0]['std_k'] ** 2, rows[-1]['std_k'] ** 2, lab), lab


def _wait(predicate, timeout_s: float, supervisor: Supervisor) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        if supervisor.poll(0.05):
            raise RuntimeError('a node died during the comparison')
    return predicate()


def compare_setting(item: comparison.Setting, own: Dict[str, Any], params_file: Path,
                    namespace: str, echo, pairs: int, compose: Any = True) -> Dict[str, Any]:
    """Run the comparison of one setting through the suite; return measured and predicted."""
    shots = int(own['shots'])
    n_batches = int(own['segment_batches'])
    model = comparison.compare(item, shots=shots)
    cycle = max(model.ramsey.cycle_time_s, model.qsp.cycle_time_s)
    time_scale = float(own['batches_per_wall_s']) * shots * cycle
    timing = comparison.timing_of(item, shots=shots)
    targets = {
        'ramsey': {'protocol': 'ramsey', 't_over_t2star': model.ramsey_t_over_t2star},
        'qsp': {'protocol': 'qsp', 'depth': item.depth,
                't_over_t2star': model.qsp_t_over_t2star}}
    sequencer = dict(timing, **targets['ramsey'])
    commands = suite_commands([namespace], None, [params_file],
                              {'sim_backend': {'time_scale': time_scale},
                               'sequencer': sequencer}, compose=compose)
    ros = _Ros(namespace)
    node = ros.node
    segments: Dict[str, List[Dict[str, float]]] = {'ramsey': [], 'qsp': []}
    try:
        with Supervisor(commands, echo=echo) as supervisor:
            def tracking() -> bool:
                return any(node.program_id(r['content_hash']).startswith(('target', 'retune'))
                           for r in node.estimates[-3:])

            if not _wait(tracking, float(own['wall_timeout_s']), supervisor):
                raise RuntimeError(f'{item.name}: the loop did not reach its target')
            order = ['ramsey', 'qsp'] * pairs
            for i, kind in enumerate(order):
                mark = 0 if i == 0 else len(node.programs)
                start_estimates = len(node.estimates)
                if i > 0:
                    ros.set_parameters('nv_sequencer', targets[kind])

                def hashes() -> set:
                    return {p['content_hash'] for p in node.programs[mark:]
                            if p['program_id'].startswith(('target', 'retune'))
                            and p['protocol'] == ('qsp' if kind == 'qsp' else 'ramsey')}

                def rows() -> List[Dict[str, Any]]:
                    keep = hashes()
                    return [r for r in node.estimates[start_estimates:]
                            if r['content_hash'] in keep]

                # The first segment starts at the hand-over: its first n batches settle the
                # posterior (not counted).
                skip = n_batches if i == 0 else 0
                if not _wait(lambda: len(rows()) > skip + n_batches,
                             float(own['wall_timeout_s']), supervisor):
                    raise RuntimeError(f'{item.name}: segment {i} ({kind}) got '
                                       f'{len(rows())} estimates')
                measured = _segment_rate(rows()[skip:skip + n_batches + 1])
                if measured is not None:
                    segments[kind].append({'rate_k2_s': measured[0], 'lab_s': measured[1]})
    finally:
        ros.close()
    ram = np.array([s['rate_k2_s'] for s in segments['ramsey']])
    qsp = np.array([s['rate_k2_s'] for s in segments['qsp']])
    gain = float(qsp.mean() / ram.mean())
    # Standard error of a ratio of means from the segment spreads (first order).
    rel = math.sqrt((qsp.std(ddof=1) / qsp.mean()) ** 2 / qsp.size
                    + (ram.std(ddof=1) / ram.mean()) ** 2 / ram.size)
    return {
        'setting': item.name, 'description': item.description, 'depth': item.depth,
        't_ovh_s': item.t_ovh_s, 't_dose_s': item.t_dose_s, 't_p_s': item.t_p_s,
        'time_scale': time_scale, 'shots_per_batch': shots, 'segment_batches': n_batches,
        'segments': segments,
        'ramsey_t_over_t2star': model.ramsey_t_over_t2star,
        'qsp_t_over_t2star': model.qsp_t_over_t2star,
        'measured_gain': gain, 'measured_gain_stderr': gain * rel,
        'paper_g_rate': item.paper_g_rate, 'model_g_rate': model.g_rate,
        'model_photon_gain': model.photon_gain,
        'gain_over_paper': gain / item.paper_g_rate,
        'eta_measured_k_sqrt_hz': {'ramsey': 1.0 / math.sqrt(ram.mean()),
                                   'qsp': 1.0 / math.sqrt(qsp.mean())},
        'eta_predicted_k_sqrt_hz': {'ramsey': model.ramsey.eta_t_k_sqrt_hz,
                                    'qsp': model.qsp.eta_t_k_sqrt_hz},
        # eta_T measured / model
        'eta_ratio': {'ramsey': model.ramsey.eta_t_k_sqrt_hz ** -1 / math.sqrt(ram.mean()),
                      'qsp': model.qsp.eta_t_k_sqrt_hz ** -1 / math.sqrt(qsp.mean())}}


def run_compare(args: argparse.Namespace) -> int:
    """Run the comparison of every setting asked for; print the JSON result."""
    params_file = Path(args.params_file) if args.params_file else suite.params_file_path(
        COMPARE_PARAMS)
    own = read_section(params_file, 'nv_demo_compare')
    if args.segment_batches:
        own['segment_batches'] = args.segment_batches
    pairs = args.pairs or int(own['pairs'])
    names = (args.settings.split(',') if args.settings
             else [s.name for s in comparison.SETTINGS])
    printer = StatusPrinter(period_s=args.status_period)
    echo = _echo_with(printer, args.quiet)
    results = []
    wall0 = time.monotonic()
    for name in names:
        item = comparison.setting(name)
        start = time.monotonic()
        row = compare_setting(item, own, params_file, args.namespace, echo, pairs,
                              compose=args.compose)
        row['wall_s'] = time.monotonic() - start
        results.append(row)
        print(f'[compare] {name}: measured gain {row["measured_gain"]:.4f} +- '
              f'{row["measured_gain_stderr"]:.4f}, paper G_rate {item.paper_g_rate}, model '
              f'photon gain {row["model_photon_gain"]:.4f}; eta_T measured / model: Ramsey '
              f'{row["eta_ratio"]["ramsey"]:.3f}, QSP {row["eta_ratio"]["qsp"]:.3f} '
              f'({row["wall_s"]:.0f} s wall)', flush=True)
    output = {'settings': results, 'wall_s': time.monotonic() - wall0,
              'temperature_k': T_TARGET_K}
    text = json.dumps(output, indent=2)
    if args.json:
        Path(args.json).write_text(text + '\n', encoding='utf-8')
    print(text, flush=True)
    return EXIT_OK


# ============================================================================ main
def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='nv-demo', description='The closed-loop NV thermometry demo: the suite through '
        'a ramp across the hydrogel transition and a step, recorded, with the replay report; '
        "--compare: Ramsey against QSP at the paper's settings.")
    parser.add_argument('--compare', action='store_true',
                        help='run the comparison (Ramsey vs QSP) instead of the scenario')
    parser.add_argument('--out', help='scenario: recording directory (default '
                        'recordings/demo_<UTC time>); the bag is OUT/<ns>, the report OUT/report')
    parser.add_argument('--params-file', help='scenario/comparison parameter file (default '
                        "the package's config/demo.yaml or config/compare.yaml)")
    parser.add_argument('--namespace', default=suite.DEFAULT_NAMESPACE)
    parser.add_argument('--backend', choices=sorted(suite.BACKENDS),
                        default=suite.SIM_BACKEND.role,
                        help='scenario: the backend, sim_backend (default) or pulse_streamer '
                        '(the Pulse Streamer driver on its simulated device: config/'
                        'demo_pulse_streamer.yaml after the scenario file)')
    add_live_options(parser)
    add_compose_option(parser)
    parser.add_argument('--lab-scale', type=float, default=1.0,
                        help="scenario: multiply the trajectory's times and the lab duration")
    parser.add_argument('--time-scale', type=float, default=None,
                        help="scenario: the backend's time_scale (default: the file's)")
    parser.add_argument('--shots', type=int, default=None,
                        help="scenario: shots per batch (default: the file's)")
    parser.add_argument('--lab-duration', type=float, default=None,
                        help="scenario: stop after this lab time [s] (default: the file's)")
    parser.add_argument('--settings', help='comparison: comma list of settings (default all: '
                        + ','.join(s.name for s in comparison.SETTINGS) + ')')
    parser.add_argument('--pairs', type=int, default=0,
                        help='comparison: Ramsey/QSP segment pairs per setting')
    parser.add_argument('--segment-batches', type=int, default=0,
                        help='comparison: batches per segment')
    parser.add_argument('--json', help='comparison: also write the JSON result here')
    parser.add_argument('--status-period', type=float, default=5.0,
                        help='seconds between status lines when not on a terminal')
    parser.add_argument('--quiet', action='store_true',
                        help='forward only warnings and errors of the nodes')
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of ``nv-demo``."""
    args = _parser().parse_args(argv)
    if args.lab_scale <= 0.0 or (args.time_scale is not None and args.time_scale < 0.0):
        print('nv-demo: --lab-scale must be > 0 and --time-scale >= 0', file=sys.stderr)
        return EXIT_USAGE
    problem = live_option_error(args) or (args.compare and args.live and
                                          '--live is for the scenario, not --compare')
    if problem:
        print(f'nv-demo: {problem}', file=sys.stderr)
        return EXIT_USAGE
    # Discovery on this host, as nv-suite: for the nodes and the demo's own status node.
    os.environ[suite.DISCOVERY_RANGE_VARIABLE] = suite.discovery_range(os.environ)
    return run_compare(args) if args.compare else run_demo(args)


if __name__ == '__main__':
    sys.exit(main())
