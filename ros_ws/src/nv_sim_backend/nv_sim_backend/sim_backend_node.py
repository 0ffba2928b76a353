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
The simulated backend node: pulse program in, photon counts out.

A thin node over the ROS-free :class:`nv_core.simulation.SimulatedSensor` (the backend
interface a hardware driver would also implement). Every received program is checked (shape,
then nv_core's validation, then the sensor's limits and interlock in ``arm``) and answered on
``program_status``; an accepted program replaces the running one at the next batch boundary
(the timer and the subscription share one single-threaded executor, so ``arm`` always runs
between two batches). The running program repeats, batch after batch, until replaced.

Topics (relative to the node's namespace, default ``/nv``):

- subscribes ``program`` (``nv_msgs_py/msg/PulseProgram``, latched, queue of 1000:
  ``PROGRAM_SUBSCRIPTION_QOS``); runs only the programs of the nodes in ``program_sources``
  (default ``['nv_sequencer']``, the sequencer of its namespace; ``['*']``: any sender), the
  sender found from the publisher's GID in the graph (``nv_bridge.backend_node``'s
  ``ProgramReceiver``); others are rejected with field ``source``, naming the sender
- publishes ``program_status`` (``nv_msgs_py/msg/ProgramStatus``), one per received program
- publishes ``counts`` (``nv_msgs_py/msg/PhotonCounts``), one per batch
  (``COUNTS_PUBLISHER_QOS``: transient-local, a late recorder gets the last 100),
  stamped with ROS time, carrying the lab-time span, ``batch_seq`` and ``backend_instance_id``
- publishes ``sim/true_temperature`` (``sensor_msgs/msg/Temperature``, degrees Celsius), the
  truth of a batch (its shot-weighted mean), stamped with the lab time of the batch midpoint
  (evaluation only): of every batch, or with ``truth_period_s`` > 0 of the first batch, of
  one whose lab clock went back (a restart) and of the first batch at least that much lab
  time after the last one published (:func:`nv_bridge.streams.publication_due`, the rule of
  the estimator's ``publish_period_s``: with equal periods the truth comes with the batches
  that end an estimate); the replay interpolates the batches between
  (:meth:`nv_recording.replay.Recording.batch_truth`)
- publishes ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``), once per second

Lab time. A batch of N shots covers N t_cyc of lab time. With ``time_scale`` s > 0 a batch is
published once s times the wall time since the first batch began (the first program accepted,
once the start gate is open) has reached the batch's lab end (s = 1: real time); with s = 0
batches run back to back, at most ``MAX_BATCHES_PER_TICK`` or ``FAST_TICK_S`` of work per
timer callback (a tick every ``FAST_TICK_S``) so that the executor still serves ``program``, and
an estimator in the same container (the same executor) takes each group of batches at most
~``FAST_TICK_S`` after its first.

Start gate (``start_gate_node``, ``start_gate_topics``, ``start_gate_timeout_s``,
:mod:`nv_bridge.start_gate`): when recording, no batch runs until the recorder of the
namespace records the stack's topics (programs are answered meanwhile), so the bag holds every
batch from ``batch_seq`` 0; off by default (``ros2 run``), set by ``nv-suite``, ``nv-demo`` and
the launch file when they record.

Trajectory of the true temperature (parameters read at start): constant at
``true_temperature_k`` unless exactly one trajectory is selected: ``ramp_k_per_s``,
``sinusoid_amplitude_k`` (with ``sinusoid_period_s``), ``step_to_k`` (with ``step_at_s``) or
``random_walk_k2_per_s`` non-zero selects a ramp, a sinusoid, a step or a random walk from
``true_temperature_k``; ``trajectory_waypoints``, a flat list of lab times and temperatures
t0, T0, t1, T1, ... [s, K] (times non-decreasing, at least one pair), selects the
piecewise-linear trajectory through them
(:class:`nv_core.simulation.trajectories.PiecewiseTrajectory`: linear between waypoints, T0
before t0, the last T after the last time, a time given twice a step), e.g.
``trajectory_waypoints: [0.0, 304.5, 20.0, 304.5, 60.0, 306.5, 80.0, 306.5, 80.0, 305.5]``
(a ramp through T_c, then a step down); it does not use ``true_temperature_k``. Its default
``[0.0]`` (a single value: ROS cannot declare an empty floating-point array) means off; any
other odd length is refused. A message on ``sim/set_temperature``
(``sensor_msgs/msg/Temperature``, degrees Celsius, reliable) switches the trajectory to the
external one (:class:`nv_core.simulation.ExternalTrajectory`, starting from the current true
temperature) and sets the value from the backend's current lab time on, i.e. from the next
batch; later messages set it again.

Limits and interlock (parameters read at start, :class:`nv_core.simulation.BackendLimits`):
``max_depth``, ``max_shots_per_batch``, ``max_programs_per_s``, ``optical_duty_max`` and
``microwave_duty_max`` (1 = off); a program above a duty ceiling is rejected naming
``optical_duty`` or ``microwave_duty``, or with ``stretch_on_duty_violation:=1`` accepted with
its idle time (``t_dose_s``) raised to meet the ceilings, the stretch reported in the
``reason`` of the accepted ``ProgramStatus`` (``accepted; idle stretched: t_dose_s 0 ->
1.2e-05 s (cycle x 3.52) to meet optical_duty_max 0.2``); the counts then carry the stretched
program and their lab spans use its cycle time.

Imperfections (read at start, all off by default, :class:`nv_core.simulation.Imperfections`):
``background_photons``, ``detuning_hz``, ``amplitude_error``, ``true_t2_star_s`` (0: the
model's T2*) and ``efficiency_drift_per_s`` (linear drift eta = 1 + r t of the collection
efficiency). If a batch cannot be simulated (the drifted efficiency or the trajectory leaves
its domain) the backend stops publishing, logs the error once and reports it on
``/diagnostics`` (level ERROR) until a new program is accepted.
"""


import sys
import time
from typing import Any, Dict, List, Optional
import uuid

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from nv_bridge.backend_node import (counts_msg, ProgramDesk, ProgramReceiver,
                                    true_temperature_msg)
from nv_bridge.backend_parameters import (build_limits, build_sources, check_shots_per_batch,
                                          LIMIT_PARAMETERS, SHOTS_PER_BATCH, SOURCE_PARAMETERS)
from nv_bridge.node_runtime import Component, declare_parameters, health, ParameterSpec, \
    run_component
from nv_bridge.qos import (COUNTS_PUBLISHER_QOS, COUNTS_QOS, DEFAULT_QOS,
                           STATUS_PUBLISHER_QOS)
from nv_bridge.start_gate import DEFAULT_TOPICS, gate_parameters, StartGate
from nv_bridge.streams import publication_due
from nv_core.errors import FieldError, NVCoreError
from nv_core.parameters import ZERO_CELSIUS_K
from nv_core.simulation import (ArmReport, BackendLimits, ExternalTrajectory, Imperfections,
                                make_trajectory, microwave_duty, optical_duty,
                                SimulatedSensor, TemperatureTrajectory)
from nv_core.simulation.trajectories import PiecewiseTrajectory
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from rclpy.node import Node
from sensor_msgs.msg import Temperature

#: Name of the executable (console script).
PROGRAM = 'nv-sim-backend'
#: What the executable does (its ``--help``).
DESCRIPTION = 'NV thermometry simulated backend node: <ns>/program in, <ns>/counts out.'

#: Period of the batch timer [s] (wall clock): in real time the batches due in a tick go out
#: together (~4 of 1000 shots), so the nodes downstream wake once for them (an rclpy wake-up
#: costs more than a batch's numerical work); a batch leaves at most this late.
TICK_S = 0.02
#: At most this many batches per timer callback.
MAX_BATCHES_PER_TICK = 50
#: At most this much wall time of batches per timer callback [s].
TICK_BUDGET_S = 0.02
#: With ``time_scale`` 0 (as fast as it goes): the period of the batch timer and its budget [s].
#: A composed estimator runs between two ticks: its estimates come at most ~this late (at
#: TICK_S, 20 ms of batches waited behind the first one: latency p99 33 ms; at 5 ms p99
#: 16-22 ms; at 3 ms 10-15 ms at the same rate, 890-1070 batches/s; at 2 ms the container
#: fell to 485-720 batches/s in four runs of five; bench (s), 2026-12-22).
FAST_TICK_S = 0.003
#: Period of the ``/diagnostics`` messages [s].
DIAGNOSTICS_PERIOD_S = 1.0

#: ``trajectory_waypoints`` meaning off (its default: an empty array has no ROS type).
WAYPOINTS_OFF = (0.0,)

#: Parameters of the node.
PARAMETERS = {
    'true_temperature_k': ParameterSpec(
        305.0, 'Simulated true temperature of the sensor [K] (the constant trajectory, or the '
        'start / centre of the others; read at start).', (200.0, 400.0)),
    'seed': ParameterSpec(0, 'Seed of the random generator of the simulated counts.',
                          (0, 2 ** 31 - 1), read_only=True),
    'ramp_k_per_s': ParameterSpec(0.0, 'Linear ramp of the true temperature [K/s] (0: off).',
                                  (-100.0, 100.0), read_only=True),
    'sinusoid_amplitude_k': ParameterSpec(
        0.0, 'Amplitude of a sinusoidal true temperature [K] (0: off).', (0.0, 100.0),
        read_only=True),
    'sinusoid_period_s': ParameterSpec(60.0, 'Period of the sinusoid [s] (lab time).',
                                       (1e-3, 1e6), read_only=True),
    'step_to_k': ParameterSpec(
        0.0, 'Temperature after a step of the true temperature [K] (0: no step).',
        (0.0, 400.0), read_only=True),
    'step_at_s': ParameterSpec(1.0, 'Lab time of the step [s].', (0.0, 1e9), read_only=True),
    'random_walk_k2_per_s': ParameterSpec(
        0.0, 'Diffusion constant D of a random-walk true temperature, Var = 2 D t [K^2/s] '
        '(0: off).', (0.0, 100.0), read_only=True),
    'trajectory_waypoints': ParameterSpec(
        list(WAYPOINTS_OFF), 'Piecewise-linear true temperature: flat list t0, T0, t1, T1, ... '
        '[s (lab time), K], times non-decreasing, a repeated time a step ([0.0]: off).',
        read_only=True),
    'background_photons': ParameterSpec(
        0.0, 'Mean background (dark) counts per shot added to both spin states (0: off).',
        (0.0, 100.0), read_only=True),
    'detuning_hz': ParameterSpec(
        0.0, 'Static detuning of the true drive from the programmed frequency [Hz] (0: off).',
        (-1e9, 1e9), read_only=True),
    'amplitude_error': ParameterSpec(
        0.0, 'Fractional pulse-amplitude error, every beta_k -> (1 + e) beta_k (0: off).',
        (-0.9, 1.0), read_only=True),
    'true_t2_star_s': ParameterSpec(
        0.0, "True T2* of the simulated sample [s] (0: the model's).", (0.0, 1.0),
        read_only=True),
    'efficiency_drift_per_s': ParameterSpec(
        0.0, 'Linear drift r of the collection efficiency, eta = 1 + r t [1/s] (0: off).',
        (-1.0, 1.0), read_only=True),
    **LIMIT_PARAMETERS,
    **SOURCE_PARAMETERS,
    **gate_parameters(DEFAULT_TOPICS + ('sim/true_temperature',)),
    'time_scale': ParameterSpec(
        1.0, 'Lab seconds per wall second (1: real time; 0: as fast as possible).',
        (0.0, 1e6), read_only=True),
    'shots_per_batch': SHOTS_PER_BATCH,
    'truth_period_s': ParameterSpec(
        0.0, 'Least lab time between two publications of sim/true_temperature [s] (0: every '
        'batch; the launch files use 0.02, as the estimate).', (0.0, 1e6), read_only=True),
}


def build_trajectory(values: Dict[str, Any],
                     rng: np.random.Generator) -> TemperatureTrajectory:
    """
    Return the true-temperature trajectory of the parameter values ``values``.

    Also the node's parameter check: two trajectories selected at once, or values that make
    no valid trajectory, raise :class:`nv_core.errors.FieldError` naming the parameter.
    """
    t0 = values['true_temperature_k']
    chosen = [name for name in ('ramp_k_per_s', 'sinusoid_amplitude_k', 'step_to_k',
                                'random_walk_k2_per_s') if values[name] != 0.0]
    waypoints = tuple(values['trajectory_waypoints'])
    if waypoints != WAYPOINTS_OFF:
        chosen.append('trajectory_waypoints')
    if len(chosen) > 1:
        raise FieldError(chosen[1], f'expected at most one trajectory parameter set, got '
                         f'{", ".join(chosen)}')
    kind = chosen[0] if chosen else ''
    try:
        if kind == 'trajectory_waypoints':
            return PiecewiseTrajectory.from_flat(waypoints)
        if kind == 'ramp_k_per_s':
            return make_trajectory('ramp', temperature_k=t0, rate_k_per_s=values[kind])
        if kind == 'sinusoid_amplitude_k':
            return make_trajectory('sinusoid', temperature_k=t0, amplitude_k=values[kind],
                                   period_s=values['sinusoid_period_s'])
        if kind == 'step_to_k':
            return make_trajectory('step', temperature_k=t0, step_at_s=values['step_at_s'],
                                   step_to_k=values[kind])
        if kind == 'random_walk_k2_per_s':
            return make_trajectory('random_walk', temperature_k=t0,
                                   diffusion_k2_per_s=values[kind],
                                   rng=rng)
        return make_trajectory('constant', temperature_k=t0)
    except FieldError as error:
        raise FieldError(kind or 'true_temperature_k', error.reason) from None


def build_imperfections(values: Dict[str, Any]) -> Imperfections:
    """Return the simulated lab imperfections of the parameter values ``values``."""
    drift = values['efficiency_drift_per_s']
    return Imperfections(
        background_photons=values['background_photons'],
        efficiency_drift='linear' if drift != 0.0 else 'none', efficiency_rate_per_s=drift,
        detuning_hz=values['detuning_hz'], amplitude_error=values['amplitude_error'],
        t2_star_s=values['true_t2_star_s'] or None)


def check_parameters(values: Dict[str, Any]) -> None:
    """
    Check the node's parameter values together (the ``declare_parameters`` check).

    Raises :class:`nv_core.errors.FieldError` naming the parameter: two trajectories at once
    (see :func:`build_trajectory`), or ``shots_per_batch`` above ``max_shots_per_batch``.
    """
    # A throwaway generator from the declared seed: the check only builds the trajectory.
    build_trajectory(values, np.random.default_rng(values['seed']))
    check_shots_per_batch(values)
    build_sources(values, '/')


def stretch_text(report: ArmReport, limits: BackendLimits) -> str:
    """Return the ``reason`` of an accepted status: ``'accepted'``, plus the stretch if any."""
    if not report.stretched:
        return ''
    requested, run = report.requested, report.program
    ceilings = [f'{name}_max {ceiling:.6g}' for name, duty, ceiling in (
        ('optical_duty', optical_duty(requested), limits.optical_duty_max),
        ('microwave_duty', microwave_duty(requested), limits.microwave_duty_max))
        if duty > ceiling]
    return (f'accepted; idle stretched: t_dose_s {requested.t_dose_s:.6g} -> '
            f'{run.t_dose_s:.6g} s (cycle x {report.stretch_factor:.6g}) to meet '
            f'{" and ".join(ceilings)}')


class SimBackendNode(Node):
    """Receives pulse programs, runs them on the simulated sensor, publishes the counts."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_sim_backend', namespace='nv', **node_options)
        values = declare_parameters(self, PARAMETERS, check=check_parameters)
        sensor_seed, walk_seed = np.random.SeedSequence(values['seed']).spawn(2)
        self._sensor = SimulatedSensor(
            build_trajectory(values, np.random.default_rng(walk_seed)),
            np.random.default_rng(sensor_seed), limits=build_limits(values),
            imperfections=build_imperfections(values))
        self._time_scale = values['time_scale']
        self._shots_per_batch = values['shots_per_batch']
        self._truth_period_s = values['truth_period_s']
        self._truth_lab: Optional[float] = None      # lab end of the last batch with truth
        self._last_lab_end: Optional[float] = None
        self.instance_id = uuid.uuid4().hex
        self._frame_id = self.get_namespace().strip('/')
        self._program_id = ''
        self._wall_anchor: Optional[float] = None
        self._lab_anchor = 0.0
        self._desk = ProgramDesk(self.get_logger())
        self._fault = ''
        self._set_errors = 0
        # (wall time, batches, shots) at the last /diagnostics: rates over the last period.
        self._rate_mark = (time.monotonic(), 0, 0)
        self._shots_total = 0
        self._status_pub = self.create_publisher(ProgramStatus, 'program_status',
                                                 STATUS_PUBLISHER_QOS)
        self._counts_pub = self.create_publisher(PhotonCounts, 'counts', COUNTS_PUBLISHER_QOS)
        self._true_pub = self.create_publisher(Temperature, 'sim/true_temperature',
                                               COUNTS_PUBLISHER_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      DEFAULT_QOS)
        # Transient-local: a backend started after the sequencer receives the latched program.
        self._programs = ProgramReceiver(
            self, build_sources(values, self.get_namespace()), self._on_program)
        self._set_temperature_sub = self.create_subscription(
            Temperature, 'sim/set_temperature', self._on_set_temperature, COUNTS_QOS)
        self._gate = StartGate(self, values, {'counts': self._counts_pub,
                                              'program_status': self._status_pub,
                                              'sim/true_temperature': self._true_pub})
        self._counts_out = PhotonCounts()         # filled and published for every batch
        self._tick_budget_s = TICK_BUDGET_S if self._time_scale > 0.0 else FAST_TICK_S
        self._batch_timer = self.create_timer(TICK_S if self._time_scale > 0.0 else FAST_TICK_S,
                                              self._on_tick)
        self._diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD_S,
                                                    self._publish_diagnostics)
        self.get_logger().info(
            f'sim_backend started: instance {self.instance_id}, listening on '
            f'{self._programs.subscription.topic_name} (program_sources: '
            f'{self._programs.sources.describe()}), trajectory '
            f'{self._sensor.trajectory.kind} from {self._sensor.trajectory.temperature0_k} K, '
            f'time_scale {self._time_scale}, {self._gate.describe()}')

    def _on_program(self, msg: PulseProgramMsg,
                    source_error: Optional[FieldError] = None) -> None:
        # source_error: an untrusted sender (ProgramReceiver). Only the suite's own errors are
        # a rejection; anything else is a bug and propagates.
        status = self._desk.answer(
            msg, self._sensor.arm, lambda: stretch_text(self._sensor.armed, self._sensor.limits),
            source_error)
        status.header.stamp = self.get_clock().now().to_msg()
        if status.accepted:
            self._fault = ''
            self._program_id = str(msg.program_id)
        self._status_pub.publish(status)

    def _on_set_temperature(self, msg: Temperature) -> None:
        # The external trajectory, from the current lab time (the next batch) on.
        at_s = self._sensor.lab_time_s
        try:
            trajectory = self._sensor.trajectory
            if not isinstance(trajectory, ExternalTrajectory):
                trajectory = ExternalTrajectory(trajectory.temperature_k(at_s))
            trajectory.set_temperature(float(msg.temperature) + ZERO_CELSIUS_K, at_s)
        except NVCoreError as error:
            self._set_errors += 1
            if self._set_errors == 1:            # logged once, then counted
                self.get_logger().warning(f'ignored sim/set_temperature {msg.temperature!r} '
                                          f'C: {error}')
            return
        if trajectory is not self._sensor.trajectory:
            self.get_logger().info('true temperature set from sim/set_temperature: '
                                   'trajectory now external')
            self._sensor.trajectory = trajectory

    def _due(self) -> bool:
        # Whether the next batch's lab end has been reached by the scaled wall clock.
        if self._time_scale == 0.0:
            return True
        report = self._sensor.armed
        shots = self._shots_per_batch or report.program.shots
        end = self._sensor.lab_time_s + shots * report.cycle_time_s
        return (end - self._lab_anchor
                <= (time.monotonic() - self._wall_anchor) * self._time_scale)

    def _on_tick(self) -> None:
        if self._sensor.armed is None or self._fault or not self._gate.is_open():
            return
        start = time.monotonic()
        if self._wall_anchor is None:            # the scaled clock starts with the first batch
            self._wall_anchor = start
            self._lab_anchor = self._sensor.lab_time_s
        for _ in range(MAX_BATCHES_PER_TICK):
            if not self._due():
                break
            try:
                self._publish_batch()
            except NVCoreError as error:        # the simulation left its domain
                self._fault = str(error)
                self.get_logger().error(f'stopped: batch {self._sensor.batch_seq} cannot be '
                                        f'simulated: {error}')
                return
            if time.monotonic() - start > self._tick_budget_s:
                break

    def _publish_batch(self) -> None:
        report = self._sensor.armed
        batch = self._sensor.run(self._shots_per_batch or None)
        self._counts_pub.publish(counts_msg(
            report.program, batch, instance_id=self.instance_id, program_id=self._program_id,
            frame_id=self._frame_id, stamp=self.get_clock().now().to_msg(),
            out=self._counts_out))
        self._shots_total += batch.shots
        if publication_due(batch.lab_end_s, self._truth_period_s, self._truth_lab,
                           self._last_lab_end):
            self._truth_lab = batch.lab_end_s
            self._true_pub.publish(true_temperature_msg(batch, batch.true_temperature_k,
                                                        self._frame_id))
        self._last_lab_end = batch.lab_end_s

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        then, batches0, shots0 = self._rate_mark
        batches, shots = self._sensor.batch_seq, self._shots_total
        self._rate_mark = (now, batches, shots)
        wall_s = max(now - then, 1e-9)
        if self._sensor.armed is None or not self._gate.open:
            level = DiagnosticStatus.OK
            text = 'idle: no program yet' if self._sensor.armed is None else 'idle'
            if not self._gate.open:
                text += f', {self._gate.describe()}'
        else:
            level = DiagnosticStatus.OK
            text = (f'running program {self._program_id!r}, {batches} batches, '
                    f'lab time {self._sensor.lab_time_s:.6g} s, '
                    f'{(batches - batches0) / wall_s:.4g} batches/s, '
                    f'{(shots - shots0) / wall_s:.4g} shots/s')
            if self._fault:
                level = DiagnosticStatus.ERROR
                text = f'stopped: {self._fault}; {text}'
            elif self._time_scale > 0.0 and self._wall_anchor is not None:
                lag_s = (self._lab_anchor + (time.monotonic() - self._wall_anchor)
                         * self._time_scale - self._sensor.lab_time_s)
                text += f', {max(lag_s, 0.0):.3g} s of lab time behind the scaled clock'
        text += f'; {self._desk.tally()}'
        if self._set_errors:
            text += f'; {self._set_errors} sim/set_temperature values ignored'
        if isinstance(self._sensor.trajectory, ExternalTrajectory):
            text += '; trajectory external (sim/set_temperature)'

        self._diagnostics_pub.publish(health(self, level, text, 'nv_sim_backend'))


#: The node as a component (``nv-container``, entry point group ``nv_bridge.components``).
COMPONENT = Component(SimBackendNode, PROGRAM, DESCRIPTION, PARAMETERS, fast_discovery=True)


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_sim_backend nv-sim-backend``."""
    return run_component(COMPONENT, args)


if __name__ == '__main__':
    sys.exit(main())
