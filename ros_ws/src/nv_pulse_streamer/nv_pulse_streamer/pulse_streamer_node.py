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
The Pulse Streamer driver node: a managed (lifecycle) node; pulse program in, counts out.

A thin node over :class:`nv_pulse_streamer.device.PulseStreamerBackend`, speaking the topics of
the simulated backend (a sequencer and an estimator cannot tell them apart), managed as ROS 2
hardware is (``rclpy.lifecycle``, with ros2_control's meanings of the states):

- *unconfigured*: no connection. ``configure`` builds the counter (``counter_class``) and
  connects, reads the device (serial, firmware and hardware versions, channel limits), checks
  the configuration against it, sets the safe state and says it on the log and on
  ``/diagnostics`` (the key-values ``serial``, ``firmware``, ...). A failure leaves the node
  unconfigured, the device (if reached) at the safe state.
- *inactive*: connected, outputs at the **safe state** (laser, microwave switch, counter gate
  and sync low, I and Q at 0 V: ``forceFinal``, then ``constant`` all 0), no program runs; a
  program received is rejected (field ``backend_state``, reason ``inactive ...``; while
  unconfigured ``unconfigured ...``) and remembered.
- *active*: serves programs; on ``activate`` the latest program received from a trusted sender
  (e.g. the sequencer's latched one) is judged and armed, so that the loop runs without the
  sequencer sending it again.
- ``deactivate``, ``cleanup``, ``shutdown`` and every error set the safe state before anything
  else and say so; ``cleanup`` and ``shutdown`` also disconnect. An error while active (a
  device or counter exception, a lost connection, a sequence the simulated counter cannot
  simulate) abandons the batch, sets the safe state (or says that it could not: a lost
  connection), is logged and reported at ERROR on ``/diagnostics``, and ends in
  *unconfigured* through the error transition (``deactivate`` failing into ``on_error``, which
  disconnects): ``configure`` and ``activate`` resume. Device-bound parameters (the hardware
  configuration, ``counter_class``, the limits and interlock, ``shots_per_batch``, the
  simulated sample) are read at ``configure`` and refused while configured (``cleanup``
  first); ``transport``, ``program_sources`` and the start gate are read at start.

The bringup launch file and ``nv-suite --backend pulse_streamer`` configure and activate it
(``nv_bridge.lifecycle``); by hand: ``ros2 lifecycle set /nv/nv_pulse_streamer configure``.

Topics:

- subscribes ``program`` (``nv_msgs_py/msg/PulseProgram``, latched: ``PROGRAM_SUBSCRIPTION_QOS``),
  and runs only the programs of the nodes in ``program_sources`` (as the simulated backend:
  default its namespace's sequencer)
- publishes ``program_status`` (``nv_msgs_py/msg/ProgramStatus``), one per received program,
  in every state: rejected with the field and the reason (the sender, field ``source``; the
  state, field ``backend_state``; the message checks, the backend limits, the interlock, then
  the compiler's device checks), or accepted, the reason then saying what the device plays
  differently (``accepted; played with tau_s 1.33333333e-06 -> 1.333e-06 s, cycle x
  0.999842``; ``accepted; played with t_dose_s 0 -> 4.75e-06 s (lead pad 300 ns), cycle x
  1.07955``)
- publishes ``counts`` (``nv_msgs_py/msg/PhotonCounts``, a lifecycle publisher: nothing while
  not active), one per batch, carrying the program as played, the lab-time span (shots x the
  device's period; on the device a batch starts at the node's monotonic clock, so the time
  between batches counts as lab time, as it does for the sample; on the simulated device
  batches are contiguous, as in the simulated backend), ``batch_seq`` and
  ``backend_instance_id`` (new at each ``configure``: ``batch_seq`` starts at 0 again)
- publishes ``/diagnostics`` once per second and at each transition, in every state; with
  ``transport:=simulated`` also ``sim/true_temperature`` (evaluation only, as the simulated
  backend; a lifecycle publisher)

Batches: an accepted program replaces the armed one at the next batch boundary; each batch
streams the compiled shot with ``n_runs`` = ``shots_per_batch`` (0: the program's shots),
starts it, and is collected when the device reports it finished (the timer polls; the
executor keeps serving programs meanwhile). On exit the device is set to the safe state and
released. With the start gate (``start_gate_node``, set by ``nv-suite`` and the launch file
when they record: :mod:`nv_bridge.start_gate`) no batch starts until the recorder of the
namespace records the stack's topics.

Parameters: every field of :class:`nv_pulse_streamer.config.HardwareConfig` under its own
name (``config/pulse_streamer.yaml`` sets them all: ``--ros-args --params-file``), the
backend limits and interlock of the simulated backend (``max_depth``, ...,
``stretch_on_duty_violation``), ``shots_per_batch``, and:

- ``transport``: ``'device'`` (the Pulse Streamer at ``address``, counts from the counter named
  by ``counter_class``) or ``'simulated'`` (:mod:`nv_pulse_streamer.simulated_device`: a
  simulated Pulse Streamer and a simulated sample at ``simulated_true_temperature_k`` +
  ``simulated_ramp_k_per_s`` t, or along ``simulated_trajectory_waypoints`` (as the simulated
  backend's ``trajectory_waypoints``), seed ``simulated_seed``, playing at
  ``simulated_time_scale`` lab seconds per wall second; a dry run of a configuration and of the
  loop without hardware)
- ``counter_class``: ``'module:Class'`` of a :class:`nv_pulse_streamer.device.Counter`
  implementation, constructed as ``Class(config)`` (the lab's time tagger or DAQ adapter; the
  vendors' software is not on PyPI, see docs/pulse_streamer.md)
"""

from dataclasses import fields
import importlib
import sys
import time
from typing import Any, Callable, Dict, List, Optional
import uuid

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from nv_bridge.backend_node import (BACKEND_STATE_FIELD, counts_msg, ProgramDesk,
                                    ProgramReceiver, true_temperature_msg)
from nv_bridge.backend_parameters import (build_limits, build_sources, check_shots_per_batch,
                                          LIMIT_PARAMETERS, SHOTS_PER_BATCH, SOURCE_PARAMETERS)
from nv_bridge.node_runtime import (Component, declare_parameters, health, parameter_values,
                                    ParameterSpec, run_component)
from nv_bridge.qos import (COUNTS_PUBLISHER_QOS, DEFAULT_QOS,
                           STATUS_PUBLISHER_QOS)
from nv_bridge.start_gate import gate_parameters, StartGate
from nv_core.errors import FieldError, NVCoreError
from nv_core.simulation import make_trajectory, TemperatureTrajectory
from nv_core.simulation.trajectories import PiecewiseTrajectory
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_pulse_streamer.config import HardwareConfig
from nv_pulse_streamer.device import (Counter, DeviceInfo, played_text, PulseStreamerBackend,
                                      PulseStreamerTransport, Transport)
from nv_pulse_streamer.errors import DeviceError
from nv_pulse_streamer.simulated_device import (make_sample, SimulatedCounter,
                                                SimulatedPulseStreamer)
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import Temperature

#: Name of the executable (console script).
PROGRAM = 'nv-pulse-streamer'
#: What the executable does (its ``--help``).
DESCRIPTION = ('NV thermometry hardware backend for a Swabian Pulse Streamer 8/2: '
               '<ns>/program in, compiled and streamed, <ns>/counts out.')
#: Period of the batch timer [s] (wall clock).
TICK_S = 0.002
#: Period of the ``/diagnostics`` messages [s].
DIAGNOSTICS_PERIOD_S = 1.0
TRANSPORTS = ('device', 'simulated')
#: What the safe state is, as the log and /diagnostics say it.
SAFE_TEXT = 'laser, microwave switch, counter gate and sync low, I and Q at 0 V'

#: One line per hardware configuration value (the ROS parameter descriptions).
CONFIG_TEXT = {
    'address': 'IP address or host name of the Pulse Streamer.',
    'laser_channel': 'Digital output of the laser (AOM driver TTL), 0..7.',
    'mw_switch_channel': 'Digital output of the microwave switch, 0..7.',
    'counter_gate_channel': 'Digital output of the photon counter gate, 0..7.',
    'sync_channel': 'Digital output of the shot marker, 0..7.',
    'i_channel': 'Analog output to the I input of the IQ modulator, 0 or 1.',
    'q_channel': 'Analog output to the Q input of the IQ modulator, 0 or 1.',
    'laser_delay_s': 'Laser (AOM) delay, programmed edge to light at the sample [s].',
    'mw_switch_delay_s': 'Microwave switch delay [s].',
    'counter_gate_delay_s': 'Counter gate delay [s].',
    'sync_delay_s': 'Shot marker delay [s].',
    'iq_delay_s': 'I/Q path delay [s].',
    'pulse_mode': "x-rotations: 'amplitude' (in t_p, amplitude scaled) or 'duration'.",
    'rabi_frequency_hz': 'Rabi frequency at rabi_amplitude_v [Hz].',
    'rabi_amplitude_v': 'I/Q amplitude of the Rabi calibration and of duration pulses [V].',
    'amplitude_limit_v': 'Largest |I| and |Q| programmed [V] (<= 1).',
    'iq_phase_sign': 'Sign s of I = A cos(s phi), Q = A sin(s phi): +1 or -1.',
    'iq_settle_s': 'I/Q set this long before the switch opens [s].',
    'iq_hold_s': 'I/Q held this long after the switch closes [s].',
    'mw_source_frequency_hz': 'Carrier frequency of the microwave source [Hz].',
    'max_detuning_hz': 'Largest |f_mw - f_source| played by phase advance [Hz].',
    'laser_mw_guard_s': 'Least time between laser and microwaves at the sample [s].',
    'gate_start_s': 'Counter gate start after the readout laser edge [s].',
    'gate_length_s': 'Counter gate length [s] (0: to the end of the readout).',
    'sync_pulse_s': 'Length of the shot marker [s].',
    'min_digital_pulse_s': 'Shortest digital level the device plays [s].',
    'min_analog_segment_s': 'Shortest analog level the device plays [s].',
    'max_sequence_steps': 'Most steps of one streamed sequence.',
}
_DEFAULTS = HardwareConfig()
#: Parameters of the node.
PARAMETERS: Dict[str, ParameterSpec] = {
    f.name: ParameterSpec(getattr(_DEFAULTS, f.name), CONFIG_TEXT[f.name])
    for f in fields(HardwareConfig)}
PARAMETERS.update({
    'transport': ParameterSpec('device', "'device' (the Pulse Streamer at address) or "
                               "'simulated' (simulated device and sample: a dry run).",
                               read_only=True),
    'counter_class': ParameterSpec('', "'module:Class' of the photon counter (a "
                                   'nv_pulse_streamer.device.Counter, built as Class(config)); '
                                   'needed with transport device.'),
    **LIMIT_PARAMETERS,
    **SOURCE_PARAMETERS,
    **gate_parameters(),
    'shots_per_batch': SHOTS_PER_BATCH,
    'simulated_true_temperature_k': ParameterSpec(
        305.0, 'transport simulated: true temperature of the simulated sample at lab time 0 [K].',
        (200.0, 400.0)),
    'simulated_ramp_k_per_s': ParameterSpec(
        0.0, 'transport simulated: linear ramp of the true temperature [K/s].',
        (-100.0, 100.0)),
    'simulated_trajectory_waypoints': ParameterSpec(
        [0.0], 'transport simulated: piecewise-linear true temperature t0, T0, t1, T1, ... '
        "[s, K] (as the simulated backend's trajectory_waypoints; [0.0]: off)."),
    'simulated_seed': ParameterSpec(0, 'transport simulated: seed of the simulated counts.',
                                    (0, 2 ** 31 - 1)),
    'simulated_time_scale': ParameterSpec(
        1.0, 'transport simulated: lab seconds per wall second (0: as fast as possible).',
        (0.0, 1e6)),
})
#: The device-bound parameters: read at ``configure``, refused while configured.
DEVICE_BOUND = frozenset(
    [f.name for f in fields(HardwareConfig)] + ['counter_class', 'shots_per_batch']
    + list(LIMIT_PARAMETERS) + [name for name in PARAMETERS if name.startswith('simulated_')])
for _name in DEVICE_BOUND:
    _spec = PARAMETERS[_name]
    PARAMETERS[_name] = _spec._replace(read_only=False,
                                       description=_spec.description + ' (read at configure)')
#: The field of a program rejected because the driver is not active.
STATE_FIELD = BACKEND_STATE_FIELD


def build_config(values: Dict[str, Any]) -> HardwareConfig:
    """Return the hardware configuration of the parameter values ``values``."""
    return HardwareConfig.from_dict(values, allow_extra=True)


def load_counter(path: str, config: HardwareConfig) -> Counter:
    """Import ``'module:Class'`` and return ``Class(config)`` (a :class:`Counter`)."""
    module_name, _, class_name = path.partition(':')
    if not module_name or not class_name:
        raise FieldError('counter_class', f"expected 'module:Class', got {path!r}")
    try:
        factory = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as error:
        raise FieldError('counter_class', f'cannot import {path!r}: {error}') from None
    counter = factory(config)
    if not isinstance(counter, Counter):
        raise FieldError('counter_class', f'{path!r} made a {type(counter).__name__}, '
                         f'not a nv_pulse_streamer.device.Counter')
    return counter


def simulated_trajectory(values: Dict[str, Any]) -> TemperatureTrajectory:
    """Return the true temperature of the simulated sample (``transport:=simulated``)."""
    waypoints = tuple(values['simulated_trajectory_waypoints'])
    ramp = values['simulated_ramp_k_per_s']
    if waypoints != (0.0,):
        if ramp:
            raise FieldError('simulated_ramp_k_per_s', 'expected 0 with '
                             'simulated_trajectory_waypoints')
        try:
            return PiecewiseTrajectory.from_flat(waypoints)
        except FieldError as error:
            raise FieldError('simulated_trajectory_waypoints', error.reason) from None
    if ramp:
        return make_trajectory('ramp', temperature_k=values['simulated_true_temperature_k'],
                               rate_k_per_s=ramp)
    return make_trajectory('constant', temperature_k=values['simulated_true_temperature_k'])


def check_parameters(values: Dict[str, Any]) -> None:
    """Check the node's parameter values together (the ``declare_parameters`` check)."""
    build_config(values)
    simulated_trajectory(values)
    build_limits(values)
    check_shots_per_batch(values)
    build_sources(values, '/')
    if values['transport'] not in TRANSPORTS:
        raise FieldError('transport', f'expected one of {list(TRANSPORTS)}, got '
                         f'{values["transport"]!r}')
    if values['transport'] == 'device':
        if not values['address']:
            raise FieldError('address', 'expected the Pulse Streamer address with transport '
                             'device')
        if not values['counter_class']:
            raise FieldError('counter_class', "expected 'module:Class' of a Counter with "
                             'transport device (see docs/pulse_streamer.md)')


def _refusing_invalid_transitions(callback: Callable[[Any, Any], Any],
                                  logger: Any) -> Callable[[Any, Any], Any]:
    """Wrap a ``change_state`` callback: a transition not available gets success = false."""
    def change_state(request: Any, response: Any) -> Any:
        try:
            return callback(request, response)
        except RuntimeError as error:    # RCLError: 'Transition is not registered.'
            transition = request.transition.label or request.transition.id
            logger.warning(f'refused transition {transition!r}: not available in this state '
                           f'({str(error).split(",")[0]})')
            response.success = False
            return response
    return change_state


class PulseStreamerNode(LifecycleNode):
    """The managed driver: connects at configure, plays programs while active (module doc)."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_pulse_streamer', namespace='nv', **node_options)
        values = declare_parameters(self, PARAMETERS, check=check_parameters)
        self.add_on_set_parameters_callback(self._guard_device_bound)
        # rclpy's change_state service raises out of the executor (the process dies) for a
        # transition the current state does not have (`activate` while unconfigured): answer
        # success = false instead, as rclcpp does.
        service = self._service_change_state
        service.callback = _refusing_invalid_transitions(service.callback, self.get_logger())
        self._simulated = values['transport'] == 'simulated'
        self._address = values['address']
        self._backend: Optional[PulseStreamerBackend] = None
        self._info: Optional[DeviceInfo] = None
        self._active = False
        self._finalized = False
        self._error = ''                # the error that ended the last session (until configure)
        self._erring = False            # an error while active: deactivate fails into on_error
        self._latest: Optional[PulseProgramMsg] = None   # the last trusted program received
        self._latest_answered = False   # ... and judged by the current session
        self._shots_per_batch = 0
        self.instance_id = ''
        self._frame_id = self.get_namespace().strip('/')
        self._program_id = ''
        self._running_id = ''
        self._desk = ProgramDesk(self.get_logger())
        self._rate_mark = (time.monotonic(), 0, 0)
        self._shots_total = 0
        self._status_pub = self.create_publisher(ProgramStatus, 'program_status',
                                                 STATUS_PUBLISHER_QOS)
        self._counts_pub = self.create_lifecycle_publisher(PhotonCounts, 'counts',
                                                           COUNTS_PUBLISHER_QOS)
        self._true_pub = (self.create_lifecycle_publisher(
            Temperature, 'sim/true_temperature', COUNTS_PUBLISHER_QOS)
            if self._simulated else None)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      DEFAULT_QOS)
        self._programs = ProgramReceiver(
            self, build_sources(values, self.get_namespace()), self._on_program)
        own = {'counts': self._counts_pub, 'program_status': self._status_pub}
        if self._true_pub is not None:
            own['sim/true_temperature'] = self._true_pub
        self._gate = StartGate(self, values, own)
        self._batch_timer = self.create_timer(TICK_S, self._on_tick)
        self._diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD_S,
                                                    self._publish_diagnostics)
        self.get_logger().info(
            f'pulse_streamer started: unconfigured, transport {values["transport"]}'
            + ('' if self._simulated else f' at {self._address}')
            + f', listening on {self._programs.subscription.topic_name} (program_sources: '
            f'{self._programs.sources.describe()}), {self._gate.describe()}; configure '
            f'connects, activate serves programs')

    # ------------------------------------------------------------------ lifecycle
    def _guard_device_bound(self, parameters: List[Parameter]) -> SetParametersResult:
        changed = sorted(p.name for p in parameters if p.name in DEVICE_BOUND)
        if changed and self._backend is not None:
            return SetParametersResult(
                successful=False, reason=f'{", ".join(changed)}: read-only while configured '
                '(device-bound: cleanup first, then set and configure)')
        return SetParametersResult(successful=True)

    def _make_backend(self, values: Dict[str, Any]) -> PulseStreamerBackend:
        config = build_config(values)
        if self._simulated:
            transport: Transport = SimulatedPulseStreamer(
                time_scale=values['simulated_time_scale'])
            sample = make_sample(simulated_trajectory(values),
                                 np.random.default_rng(values['simulated_seed']))
            counter: Counter = SimulatedCounter(transport, sample, config)
        else:
            counter = load_counter(values['counter_class'], config)
            transport = PulseStreamerTransport(config.address)
        return PulseStreamerBackend(config, transport, counter, limits=build_limits(values),
                                    lab_clock=None if self._simulated else time.monotonic)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Connect, read and check the device, set the safe state: *inactive*."""
        values = parameter_values(self, PARAMETERS)
        backend = None
        try:
            backend = self._make_backend(values)
            info = backend.connect()
            backend.safe()
        except NVCoreError as error:        # DeviceError, FieldError (counter_class), ...
            safe = self._close(backend) if backend is not None else 'nothing connected'
            self._error = f'configure failed: {error}'
            self.get_logger().error(f'{self._error}; {safe}; still unconfigured')
            self._publish_diagnostics()
            return TransitionCallbackReturn.FAILURE
        self._backend, self._info, self._error = backend, info, ''
        self._shots_per_batch = values['shots_per_batch']
        self.instance_id = uuid.uuid4().hex
        self._program_id = self._running_id = ''
        self._latest_answered = False
        self._rate_mark = (time.monotonic(), 0, 0)
        self.get_logger().info(
            f'configured: {info.hardware} serial {info.serial}, firmware {info.firmware}, '
            f'{info.digital_channels} digital and {info.analog_channels} analog outputs '
            f'(+-{info.analog_range_v:g} V)'
            + ('' if self._simulated else f' at {self._address}')
            + f'; outputs at the safe state ({SAFE_TEXT}); instance {self.instance_id}; '
            'inactive: activate serves programs')
        self._publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Serve programs: the latest one received is judged and armed now."""
        self._active = True
        super().on_activate(state)                  # the lifecycle publishers
        self.get_logger().info('active: serving programs')
        if self._latest is not None and not self._latest_answered:
            self._answer(self._latest)
        self._publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Set the safe state first, then *inactive* (an error while active: into on_error)."""
        if self._erring:                            # the safe state was set at the error
            return TransitionCallbackReturn.ERROR
        safe = self._to_safe()
        super().on_deactivate(state)
        if self._error:
            self.get_logger().error(f'deactivated: {safe}')
            return TransitionCallbackReturn.ERROR
        self.get_logger().info(f'deactivated: {safe}; inactive: programs are rejected until '
                               'activate')
        self._publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Set the safe state, disconnect: *unconfigured*."""
        safe = self._close(self._backend)
        self.get_logger().info(f'cleaned up: {safe}; disconnected, unconfigured')
        self._publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Set the safe state, disconnect: *finalized*."""
        self._active, self._finalized = False, True
        super().on_deactivate(state)
        safe = self._close(self._backend)
        self.get_logger().info(f'shut down: {safe}; finalized')
        self._publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """After an error: the safe state (again), disconnect: *unconfigured*."""
        self._active, self._erring = False, False
        super().on_deactivate(state)
        safe = self._close(self._backend)
        self._error = self._error or 'a transition failed'
        self.get_logger().error(f'error: {self._error}; {safe}; unconfigured (configure and '
                                'activate to resume)')
        self._publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def _to_safe(self) -> str:
        """Stop serving, abandon the batch, set the safe state now; say what happened."""
        self._active = False
        if self._backend is None:
            return 'not connected'
        try:
            self._backend.safe()
        except NVCoreError as error:
            self._error = self._error or f'the safe state failed: {error}'
            return f'the safe state could not be set: {error}'
        return f'outputs at the safe state ({SAFE_TEXT})'

    def _close(self, backend: Optional[PulseStreamerBackend]) -> str:
        """Set the safe state, then release the device and the counter; say what happened."""
        self._active = False
        if backend is self._backend:
            self._backend = None
        if backend is None:
            return 'not connected'
        try:
            backend.close()
        except NVCoreError as error:
            return f'the safe state could not be set before disconnecting: {error}'
        return f'outputs at the safe state ({SAFE_TEXT})'

    # ------------------------------------------------------------------ programs, batches
    def _on_program(self, msg: PulseProgramMsg,
                    source_error: Optional[FieldError] = None) -> None:
        # source_error: an untrusted sender (ProgramReceiver), rejected before compiling.
        if source_error is None:
            self._latest, self._latest_answered = msg, self._active
        self._answer(msg, source_error)

    def _answer(self, msg: PulseProgramMsg, source_error: Optional[FieldError] = None) -> None:
        status = self._desk.answer(
            msg, self._arm,
            lambda: played_text(self._backend.armed, self._backend.compiled), source_error)
        status.header.stamp = self.get_clock().now().to_msg()
        if status.accepted:
            self._program_id = str(msg.program_id)
        if msg is self._latest and self._active:
            self._latest_answered = True
        self._status_pub.publish(status)

    def _arm(self, program) -> Any:
        if not self._active:
            state = self.state_label()
            raise FieldError(STATE_FIELD, f'{state} (the driver serves programs once '
                             'activated; it judges the latest one received then)')
        return self._backend.arm(program)

    def _on_tick(self) -> None:
        if not self._active or not self._gate.is_open():
            return
        backend = self._backend
        try:
            if backend.running:
                if not backend.finished():
                    return
                report = backend.running_report
                self._publish_batch(report, backend.collect())
            if backend.armed is not None:
                backend.start(self._shots_per_batch or None)
                self._running_id = self._program_id
        except NVCoreError as error:         # the device, the counter, the simulated sample
            self._fail(error)

    def _fail(self, error: NVCoreError) -> None:
        """Handle an error while active: the safe state first, say so, then *unconfigured*."""
        safe = self._to_safe()
        self._error = str(error)
        self.get_logger().error(f'error while active: {error}; {safe}')
        self._erring = True
        try:
            self.trigger_deactivate()        # deactivate -> ERROR -> on_error -> unconfigured
        except RuntimeError as failure:      # rclpy's RCLError: not active after all
            self._erring = False
            self.get_logger().error(f'the error transition failed: {failure}')

    def _publish_batch(self, report, batch) -> None:
        self._counts_pub.publish(counts_msg(
            report.program, batch, instance_id=self.instance_id, program_id=self._running_id,
            frame_id=self._frame_id, stamp=self.get_clock().now().to_msg()))
        self._shots_total += batch.shots
        sampled = getattr(self._backend.counter, 'last_batch', None)
        if self._true_pub is not None and sampled is not None:
            self._true_pub.publish(true_temperature_msg(batch, sampled.true_temperature_k,
                                                        self._frame_id))

    # ------------------------------------------------------------------ diagnostics
    def state_label(self) -> str:
        """Return the lifecycle state as this node sees it (``'active'``, ...)."""
        if self._active:
            return 'active'
        if self._finalized:
            return 'finalized'
        return 'inactive' if self._backend is not None else 'unconfigured'

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        then, batches0, shots0 = self._rate_mark
        backend = self._backend
        batches = backend.batch_seq if backend is not None else 0
        shots = self._shots_total
        self._rate_mark = (now, batches, shots)
        wall_s = max(now - then, 1e-9)
        level = DiagnosticStatus.OK
        state = self.state_label()
        if self._finalized:
            text = 'finalized: disconnected, outputs left at the safe state'
        elif backend is None:
            text = 'unconfigured: no connection (configure connects'
            text += ')' if self._simulated else f' to {self._address})'
        elif not self._active:
            text = 'inactive: connected, outputs at the safe state, no program runs'
        elif backend.armed is None or not self._gate.open:
            text = 'active, idle: no program yet' if backend.armed is None else 'active, idle'
            if not self._gate.open:
                text += f', {self._gate.describe()}'
        else:
            text = (f'active, running program {self._program_id!r}, {batches} batches, lab '
                    f'time {backend.lab_time_s:.6g} s, {(batches - batches0) / wall_s:.4g} '
                    f'batches/s, {(shots - shots0) / wall_s:.4g} shots/s, period '
                    f'{backend.compiled.period_ns} ns')
        if self._error:
            level = DiagnosticStatus.ERROR
            text = f'error: {self._error}; {text}'
        text += f'; {self._desk.tally()}'
        if self._simulated:
            text += '; transport simulated (no hardware)'
        array = health(self, level, text, 'nv_pulse_streamer')
        values = {'state': state, **(self._info.as_dict() if self._info is not None else {})}
        array.status[0].values = [KeyValue(key=k, value=v) for k, v in values.items()]
        self._diagnostics_pub.publish(array)

    def destroy_node(self) -> None:
        """Set the safe state and release the device, then destroy the node."""
        backend = getattr(self, '_backend', None)
        if backend is not None:
            safe = self._close(backend)
            self.get_logger().info(f'exit: {safe}; disconnected')
        super().destroy_node()


#: The node as a component (``nv-container``, entry point group ``nv_bridge.components``).
COMPONENT = Component(PulseStreamerNode, PROGRAM, DESCRIPTION, PARAMETERS, fast_discovery=True,
                      fatal_errors=(DeviceError,))


def main(args: Optional[List[str]] = None) -> int:
    """
    Entry point of ``ros2 run nv_pulse_streamer nv-pulse-streamer``.

    ``nv-pulse-streamer diagram ...`` draws a program's shot instead (no ROS:
    :mod:`nv_pulse_streamer.diagram`).
    """
    argv = sys.argv if args is None else args
    if len(argv) > 1 and argv[1] == 'diagram':
        from nv_pulse_streamer.diagram import main as diagram
        return diagram(argv[2:])
    return run_component(COMPONENT, args)


if __name__ == '__main__':
    sys.exit(main())
