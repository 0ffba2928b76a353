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
The sequencer node: which pulse program the sensor runs, and the closed loop that keeps it sharp.

A thin node over ``nv_core``: the protocol library (:func:`nv_core.library.target_program`:
:func:`~nv_core.library.build_program`, :func:`~nv_core.library.choose_protocol` for
``protocol:=auto``), the interlock check every backend applies
(:func:`nv_core.simulation.apply_limits`), and the closed loop
(:class:`nv_core.closed_loop.LoopController`: fringe localisation with a ladder of short
Ramsey stages, then the target program with its working point retuned onto the estimate).

Topics (relative to the node's namespace, default ``/nv``):

- publishes ``program`` (``nv_msgs_py/msg/PulseProgram``, latched: transient-local, depth 1),
  only when the program changes (a start, a parameter change, a stage of the localisation, a
  retune) or must be re-asserted; every program has a new ``program_id``, ``<kind>/<n>`` with
  kind ``target``, ``stage<k>``, ``retune``, ``check`` (a check block while tracking),
  ``fallback`` or ``reassert``
- subscribes ``estimate`` (``nv_msgs_py/msg/TemperatureEstimate``) with ``closed_loop:=true``
- subscribes ``program_status`` (``nv_msgs_py/msg/ProgramStatus``): a program the backend
  rejects is reported, and the last program it accepted is published again (not for a
  rejection of field ``backend_state``: a managed backend not active yet, which judges the
  latest program once activated)
- looks at ``counts`` (``nv_msgs_py/msg/PhotonCounts``) every :data:`WATCH_PERIOD_S`: the
  newest batch only (keep last 1, taken by a timer: ``LATEST_COUNTS_QOS``, nothing per
  batch in Python). Once a program of its own was accepted, a batch whose embedded program
  it did not issue (none of its recent programs, nor one as a backend plays it:
  :func:`nv_bridge.program_sources.played_from`) means that somebody else's program runs: it
  is counted, logged at WARN once per episode, and the current program is published again
  (``reassert/<n>``, at most once per :data:`REASSERT_INTERVAL_S`)
- publishes ``/diagnostics`` every ``period_s``: state, stage, running program, retunes,
  hand-overs and lost locks (``handovers``, ``lost_locks``), the age of the last estimate
  (``silent`` at WARN after ``silence_timeout_s`` without one: the last program keeps
  running), rejections, batches of programs it did not issue (WARN for
  :data:`FOREIGN_WARN_S` after the last one)

Parameters (``--help`` lists them with their ranges): the target program (``protocol``
``auto``/``ramsey``/``qsp``/``spin_echo``/``cpmg``, ``depth``, ``tau_s`` or ``t_over_t2star``
(0: the library's default), ``t_p_s``, ``t_init_s``, ``t_read_s``, ``t_dead_s``, ``t_dose_s``,
``shots``, ``operating_temperature_k``), the loop (``closed_loop``, ``localise``,
``retune_fraction``, ``min_retune_interval_s``, ``check_interval_s``, ``search_low_k``,
``search_high_k``), and the
backend's limits the sequencer respects (``max_depth``, ``optical_duty_max``,
``microwave_duty_max``, ``min_tau_s``: the shortest tau a hardware backend plays, against
which the localisation ladder is checked). Every change is validated by building the program
(a value that makes no valid program is refused with the reason, the running program
unchanged) and is published as a new program; a change of the target restarts the loop at
the last estimate.
"""

from collections import OrderedDict
import sys
import time
from typing import Any, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nv_bridge.backend_node import BACKEND_STATE_FIELD
from nv_bridge.from_msg import program_from_msg
from nv_bridge.node_runtime import Component, declare_parameters, drain, health, \
    parameter_values, ParameterSpec, run_component
from nv_bridge.program_sources import played_from
from nv_bridge.publisher_gid import GidSubscription
from nv_bridge.qos import DEFAULT_QOS, LATEST_COUNTS_QOS, PROGRAM_QOS, RESULTS_QOS, STATUS_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core.closed_loop import LoopConfig, LoopController
from nv_core.errors import FieldError, NVCoreError, OptionError
from nv_core.library import target_program, TARGET_PROTOCOLS
from nv_core.programs import MAX_DEPTH, PulseProgram
from nv_core.simulation import apply_limits, BackendLimits
from nv_msgs_py.msg import PhotonCounts, ProgramStatus, TemperatureEstimate
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from rclpy.node import Node

#: Name of the executable (console script).
PROGRAM = 'nv-sequencer'
#: What the executable does (its ``--help``).
DESCRIPTION = ('NV thermometry sequencer node: publishes pulse programs on <ns>/program and '
               'keeps the working point on <ns>/estimate.')
#: Period of the look at the newest count batch: which program runs [s].
WATCH_PERIOD_S = 0.2
#: Least wall time between two re-assertions of the current program [s].
REASSERT_INTERVAL_S = 1.0
#: ``/diagnostics`` stays at WARN this long after the last batch of a foreign program [s].
FOREIGN_WARN_S = 10.0
#: Most content hashes of count batches whose origin (own or not) is remembered.
RAN_MEMO_SIZE = 256
#: Protocols of the ``protocol`` parameter.
PROTOCOL_CHOICES = TARGET_PROTOCOLS

#: Parameters of the node.
PARAMETERS = {
    'protocol': ParameterSpec(
        'auto', 'Target protocol: auto (the largest Fisher-information rate for the overhead, '
        'pulse duration and dose floor), ramsey, qsp, spin_echo or cpmg.'),
    'depth': ParameterSpec(10, 'Depth d of a qsp (angle-table depth) or cpmg (even) program.',
                           (1, MAX_DEPTH)),
    'tau_s': ParameterSpec(0.0, 'Free-evolution time per block tau [s] (0: from t_over_t2star '
                           "or the library's optimum).", (0.0, 1.0e-3)),
    't_over_t2star': ParameterSpec(0.0, 'Interrogation time t = d tau in units of T2* (0: the '
                                   "library's optimum; ignored if tau_s > 0).", (0.0, 50.0)),
    't_p_s': ParameterSpec(5.0e-8, 'Duration of each pulse (Euler block) [s].', (0.0, 1.0e-5)),
    't_init_s': ParameterSpec(2.0e-6, 'Optical initialisation time [s].', (0.0, 1.0e-3)),
    't_read_s': ParameterSpec(3.0e-7, 'Optical readout time [s].', (1.0e-9, 1.0e-3)),
    't_dead_s': ParameterSpec(0.0, 'Dead time per cycle [s].', (0.0, 1.0e-3)),
    't_dose_s': ParameterSpec(0.0, 'Optical-dose floor on the cycle time [s] (0: none).',
                              (0.0, 1.0)),
    'shots': ParameterSpec(1000, 'Shots per batch.', (1, 1_000_000_000)),
    'operating_temperature_k': ParameterSpec(
        305.0, 'Working point of the target program before any estimate [K].', (200.0, 400.0)),
    'closed_loop': ParameterSpec(True, 'Follow the estimate: localise the fringe, retune the '
                                 'working point (false: publish the target as configured).'),
    'localise': ParameterSpec(True, 'Start with the fringe localisation (short-tau Ramsey '
                              'ladder); false: start on the target.'),
    'retune_fraction': ParameterSpec(0.1, 'Retune when the estimate has moved by this fraction '
                                     'of the fringe width.', (0.01, 1.0)),
    'min_retune_interval_s': ParameterSpec(0.2, 'Least wall time between two new programs [s].',
                                           (0.0, 3600.0)),
    'check_interval_s': ParameterSpec(
        2.0, 'While tracking, run a check block (a short-tau Ramsey for min_retune_interval_s, '
        'then the target again) every this many seconds, so that the estimator can see a jump '
        'far outside the fringe window (0: never).', (0.0, 3600.0)),
    'search_low_k': ParameterSpec(295.0, 'Low end of the localisation range [K] (the '
                                  "estimator's prior).", (200.0, 400.0)),
    'search_high_k': ParameterSpec(315.0, 'High end of the localisation range [K].',
                                   (200.0, 400.0)),
    'min_tau_s': ParameterSpec(
        0.0, "The backend's shortest tau [s] (pulse centres closer cannot be played; 0: "
        'none): a localisation ladder whose first stage is shorter is refused, naming the '
        'search range it covers.', (0.0, 1e-3)),
    'silence_timeout_s': ParameterSpec(5.0, 'Seconds without an estimate before /diagnostics '
                                       'reports the estimator silent.', (0.1, 3600.0)),
    'period_s': ParameterSpec(1.0, 'Seconds between two /diagnostics reports.', (0.01, 3600.0),
                              read_only=True),
    'max_depth': ParameterSpec(MAX_DEPTH, "The backend's largest depth (never exceeded).",
                               (1, MAX_DEPTH)),
    'optical_duty_max': ParameterSpec(1.0, "The backend's optical-duty ceiling (1: off).",
                                      (1e-6, 1.0)),
    'microwave_duty_max': ParameterSpec(1.0, "The backend's microwave-duty ceiling (1: off).",
                                        (1e-6, 1.0)),
}
#: Parameters that define the target program (a change rebuilds it).
TARGET_PARAMETERS = ('protocol', 'depth', 'tau_s', 't_over_t2star', 't_p_s', 't_init_s',
                     't_read_s', 't_dead_s', 't_dose_s', 'shots', 'operating_temperature_k')

#: Target programs built for the last parameter values (least recently used dropped first).
_TARGETS: 'OrderedDict[Tuple, Tuple[PulseProgram, str]]' = OrderedDict()
#: Most entries of :data:`_TARGETS` (a script setting parameters in a loop must not grow it).
TARGETS_MEMO_SIZE = 16


def build_target(values: Dict[str, Any]) -> Tuple[PulseProgram, str]:
    """
    Return the target program of the parameter values ``values`` and a description of it.

    Also the node's parameter check (start-up and set-parameters alike): values that make no
    valid program, or one above the backend limits, raise a
    :class:`~nv_core.errors.FieldError` naming the parameter, and are refused. Memoised on
    the values (the check and the change build the same program).
    """
    key = tuple(values[name] for name in PARAMETERS if name in TARGET_PARAMETERS
                or name in ('max_depth', 'optical_duty_max', 'microwave_duty_max'))
    if key in _TARGETS:
        _TARGETS.move_to_end(key)
        return _TARGETS[key]
    protocol = values['protocol']
    if protocol not in PROTOCOL_CHOICES:
        raise FieldError('protocol', f'expected one of {list(PROTOCOL_CHOICES)}, got '
                         f'{protocol!r}')
    if not values['search_low_k'] < values['search_high_k']:
        raise FieldError('search_low_k', 'expected search_low_k < search_high_k')
    program, text = target_program(
        protocol, **{name: values[name] for name in TARGET_PARAMETERS if name != 'protocol'})
    limits = backend_limits(values)
    try:
        apply_limits(program, limits)
    except FieldError as error:
        raise FieldError(error.field, f'{error.reason} (the backend limits configured here)'
                         ) from None
    _TARGETS[key] = (program, text)
    while len(_TARGETS) > TARGETS_MEMO_SIZE:
        _TARGETS.popitem(last=False)
    return program, text


def backend_limits(values: Dict[str, Any]) -> BackendLimits:
    """Return the backend's limits as configured on the sequencer (reject, never stretch)."""
    return BackendLimits(max_depth=values['max_depth'],
                         optical_duty_max=values['optical_duty_max'],
                         microwave_duty_max=values['microwave_duty_max'])


def loop_config(values: Dict[str, Any], target: PulseProgram) -> LoopConfig:
    """
    Return the closed loop's configuration of the parameter values ``values``.

    Raises :class:`~nv_core.errors.FieldError` (field ``'min_tau_s'``) if the ladder's first
    stage is shorter than the backend can play.
    """
    try:
        return LoopConfig(target, retune_fraction=values['retune_fraction'],
                          min_retune_interval_s=values['min_retune_interval_s'],
                          check_interval_s=values['check_interval_s'],
                          search_low_k=values['search_low_k'],
                          search_high_k=values['search_high_k'],
                          min_tau_s=values['min_tau_s'])
    except OptionError as error:
        if not str(error).startswith('min_tau_s: '):
            raise
        raise FieldError('min_tau_s', str(error)[len('min_tau_s: '):]) from None


def check_parameters(values: Dict[str, Any]) -> None:
    """Check the parameter values together: a valid target program, a playable ladder."""
    target, _ = build_target(values)
    if values['closed_loop']:
        loop_config(values, target)


class SequencerNode(Node):
    """Publishes the pulse program the sensor should run, and closes the loop on the estimate."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__('nv_sequencer', namespace='nv', **node_options)
        declare_parameters(self, PARAMETERS, check=check_parameters)
        # Latched (transient-local, depth 1): a backend started later gets the current program.
        self._program_pub = self.create_publisher(PulseProgramMsg, 'program', PROGRAM_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      DEFAULT_QOS)
        self._estimate_sub = self.create_subscription(
            TemperatureEstimate, 'estimate', self._on_estimate_ready, RESULTS_QOS)
        self._status_sub = self.create_subscription(ProgramStatus, 'program_status',
                                                    self._on_status, STATUS_QOS)
        # What the backend runs: the newest batch, taken by a timer (none per batch).
        self._counts = GidSubscription(self, PhotonCounts, 'counts', None, LATEST_COUNTS_QOS)
        self._watch_timer = self.create_timer(WATCH_PERIOD_S, self._watch_counts)
        self._ran: Dict[str, bool] = {}                 # content hash -> issued here
        self._foreign_batches = 0
        self._foreign_wall: Optional[float] = None      # when the last one was seen
        self._foreign_last = ''
        self._foreign_episode = False
        self._reasserts = 0
        self._reassert_wall: Optional[float] = None
        self._published = 0
        self._sent: Dict[str, PulseProgram] = {}       # program_id -> program, recent ones
        self._accepted: Optional[Tuple[str, PulseProgram]] = None
        self._rejected: Dict[str, int] = {}
        self._estimates = 0
        self._last_estimate_wall: Optional[float] = None
        self._last_estimate: Optional[TemperatureEstimate] = None
        self._silent_reported = False
        self._current: Optional[Tuple[str, PulseProgram]] = None
        self._started_wall = time.monotonic()
        self._setup(start=True)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._timer = self.create_timer(self.get_parameter('period_s').value,
                                        self._publish_diagnostics)
        self._publish_diagnostics()

    # -------------------------------------------------------------------- setup
    def _setup(self, start: bool) -> None:
        values = parameter_values(self, PARAMETERS)
        self._target, self._target_text = build_target(values)
        self._stretch_limits = BackendLimits(
            max_depth=values['max_depth'], optical_duty_max=values['optical_duty_max'],
            microwave_duty_max=values['microwave_duty_max'], on_duty_violation='stretch')
        self._controller: Optional[LoopController] = None
        if values['closed_loop']:
            self._controller = LoopController(loop_config(values, self._target))
            now = time.monotonic()
            if values['localise'] or not start:
                program = self._controller.start(now, self._last_estimate)
            else:
                program = self._controller.start_tracking(now)
            self._send(program, self._kind(), self._controller.reason)
        else:
            self._send(self._target, 'target', self._target_text)
        self.get_logger().info(
            f'sequencer {"started" if start else "reconfigured"}: target {self._target_text}; '
            f'closed loop {"on" if self._controller else "off"}; publishing on '
            f'{self._program_pub.topic_name}')

    def _on_parameters_set(self, parameters: List[Any]) -> None:
        # After an accepted change (checked by declare_parameters' callback).
        if any(p.name not in ('silence_timeout_s',) for p in parameters):
            self._setup(start=False)

    def _kind(self) -> str:
        ctl = self._controller
        if ctl is not None and ctl.state == 'tracking' and ctl.checking:
            return 'check'
        if ctl is None or ctl.state == 'tracking':
            return 'target' if ctl is None or not ctl.retunes else 'retune'
        return f'stage{ctl.stage}'

    # ---------------------------------------------------------------- programs
    def _send(self, program: PulseProgram, kind: str, reason: str) -> None:
        # Never publish what the backend would reject: a program above a duty ceiling (a
        # short-tau stage of the ladder has the target's laser time in a shorter cycle) gets
        # its idle time stretched to meet it, as the backend's stretch policy would.
        try:
            report = apply_limits(program, self._stretch_limits)
        except NVCoreError as error:
            self._count_rejection('sequencer:' + str(getattr(error, 'field', 'program')))
            self.get_logger().error(f'not published ({reason}): {error}; the running program '
                                    'stays', throttle_duration_sec=5.0)
            return
        if report.stretched:
            program = report.program
            reason += (f'; idle stretched to t_dose_s {program.t_dose_s:.4g} s (cycle x '
                       f'{report.stretch_factor:.4g}) for the duty ceilings')
        program_id = f'{kind}/{self._published}'
        msg = program_to_msg(program, program_id=program_id)
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.get_namespace().strip('/')
        self._program_pub.publish(msg)
        self._published += 1
        # A hash judged foreign may be this program now: judge it again (own ones stay own).
        self._ran = {h: ours for h, ours in self._ran.items() if ours}
        self._current = (program_id, program)
        self._sent[program_id] = program
        if len(self._sent) > 64:
            self._sent.pop(next(iter(self._sent)))
        self.get_logger().info(f'published {program_id} ({program.protocol} d = '
                               f'{program.depth}, tau {program.tau_s:.4g} s, working point '
                               f'{program.operating_temperature_k:.4f} K): {reason}')

    def _on_status(self, msg: ProgramStatus) -> None:
        program = self._sent.get(msg.program_id)
        if program is None or msg.content_hash != program.content_hash():
            return                                  # somebody else's program
        if msg.accepted:
            self._accepted = (msg.program_id, program)
            return
        self._count_rejection(str(msg.field) or 'program')
        if msg.field == BACKEND_STATE_FIELD:
            # A managed backend that is not active (the Pulse Streamer driver): nothing is
            # wrong with the program, and the backend judges the latest one it received once
            # activated. No fallback (it would be refused the same way).
            self.get_logger().warning(f'the backend does not serve programs yet: {msg.reason}; '
                                      f'{msg.program_id} stays the program to run',
                                      throttle_duration_sec=5.0)
            return
        self.get_logger().error(f'the backend rejected {msg.program_id}: '
                                f'{rejection_text(msg.field, msg.reason)}')
        if self._accepted is not None and self._current is not None \
                and self._current[0] == msg.program_id:
            program_id, program = self._accepted
            self._send(program, 'fallback', f'the backend rejected {msg.program_id}: back to '
                       f'{program_id}')

    def _watch_counts(self) -> None:
        newest = self._counts.latest()
        if newest is not None:
            self._on_counts(newest[0])

    def _on_counts(self, msg: PhotonCounts) -> None:
        if self._accepted is None:
            return          # before the backend took a program of ours: nothing to assert
        content_hash = str(msg.program.content_hash)
        ours = self._ran.get(content_hash)
        if ours is None:
            ours = self._issued(msg.program)
            if len(self._ran) >= RAN_MEMO_SIZE:
                self._ran.clear()
            self._ran[content_hash] = ours
        if ours:
            if self._foreign_episode:
                self._foreign_episode = False
                self.get_logger().info("the backend runs this sequencer's program again")
            return
        self._foreign_batches += 1
        self._foreign_wall = time.monotonic()
        self._foreign_last = f'{msg.program.program_id!r} ({content_hash[:12]})'
        if not self._foreign_episode:
            self._foreign_episode = True
            self.get_logger().warning(
                f'the backend runs a program this sequencer did not issue: '
                f'{self._foreign_last}; re-asserting {self._current[0] if self._current else ""}'
                ' (further batches are counted on /diagnostics)')
        now = time.monotonic()
        if self._current is not None and (self._reassert_wall is None
                                          or now - self._reassert_wall >= REASSERT_INTERVAL_S):
            self._reassert_wall = now
            self._reasserts += 1
            program_id, program = self._current
            self._send(program, 'reassert', f'counts carry {self._foreign_last}, not a program '
                       f'of this sequencer: {program_id} again')

    def _issued(self, program_msg: Any) -> bool:
        # Whether a batch's program is one of the recent programs of this sequencer, as sent
        # or as a backend plays it (a stretched idle time, tau on the device's clock).
        try:
            ran = program_from_msg(program_msg)
        except NVCoreError:
            return False
        return any(played_from(issued, ran) for issued in self._sent.values())

    def _count_rejection(self, kind: str) -> None:
        self._rejected[kind] = self._rejected.get(kind, 0) + 1

    # ---------------------------------------------------------------- estimates
    def _on_estimate_ready(self, msg: TemperatureEstimate) -> None:
        # The estimate the executor took, then those waiting behind it (nv_bridge's drain).
        self._on_estimate(msg)
        drain(self._estimate_sub, self._on_estimate)

    def _on_estimate(self, msg: TemperatureEstimate) -> None:
        self._estimates += 1
        self._last_estimate = msg
        self._last_estimate_wall = time.monotonic()
        if self._silent_reported:
            self._silent_reported = False
            self.get_logger().info('estimates again')
        if self._controller is None:
            return
        try:
            program = self._controller.on_estimate(msg, self._last_estimate_wall)
        except NVCoreError as error:
            self._count_rejection('estimate')
            self.get_logger().warning(f'estimate ignored: {error}', throttle_duration_sec=5.0)
            return
        if program is not None:
            self._send(program, self._kind(), self._controller.reason)

    # -------------------------------------------------------------- diagnostics
    def _publish_diagnostics(self) -> None:
        level = DiagnosticStatus.OK
        ctl = self._controller
        now = time.monotonic()
        age = None if self._last_estimate_wall is None else now - self._last_estimate_wall
        quiet = now - (self._started_wall if self._last_estimate_wall is None
                       else self._last_estimate_wall)
        timeout = self.get_parameter('silence_timeout_s').value
        silent = ctl is not None and quiet > timeout
        parts = [f'running {self._current[0] if self._current else "nothing"}',
                 f'state {ctl.state if ctl else "open loop"}'
                 + (f' (stage {ctl.stage})' if ctl is not None and ctl.stage is not None
                    else ''),
                 f'{self._published} programs published',
                 f'{ctl.retunes if ctl else 0} retunes',
                 f'{self._estimates} estimates']
        if silent:
            level = DiagnosticStatus.WARN
            parts.append(f'estimator silent for {quiet:.1f} s'
                         + (' (no estimate yet)' if age is None else '')
                         + ': the last program keeps running')
            if not self._silent_reported:
                self._silent_reported = True
                self.get_logger().warning(parts[-1])
        if self._rejected:
            level = max(level, DiagnosticStatus.WARN)
            parts.append('rejections ' + ', '.join(
                f'{k}: {v}' for k, v in sorted(self._rejected.items())))
        if self._foreign_batches:
            ago = now - self._foreign_wall
            if ago < FOREIGN_WARN_S:
                level = max(level, DiagnosticStatus.WARN)
            parts.append(f'{self._foreign_batches} batches seen of programs this sequencer '
                         f'did not issue (last {self._foreign_last}, {ago:.1f} s ago), its '
                         f'program re-asserted {self._reasserts} times')
        array = health(self, level, '; '.join(parts), 'nv_sequencer')
        status = array.status[0]
        values = {'state': ctl.state if ctl else 'open_loop',
                  'stage': '' if ctl is None or ctl.stage is None else str(ctl.stage),
                  'program_id': self._current[0] if self._current else '',
                  'programs_published': str(self._published),
                  'retunes': str(ctl.retunes if ctl else 0),
                  'handovers': str(ctl.handovers if ctl else 0),
                  'lost_locks': str(ctl.lost_locks if ctl else 0),
                  'estimates': str(self._estimates),
                  'estimate_age_s': '' if age is None else f'{age:.3f}',
                  'foreign_batches': str(self._foreign_batches),
                  'reasserts': str(self._reasserts),
                  'target': self._target_text}
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        self._diagnostics_pub.publish(array)


def rejection_text(field: str, reason: str) -> str:
    """
    Return ``field: reason`` of a rejection, the field named once.

    A backend's ``reason`` is its error's text, which names the field already
    (``nv_core.errors.FieldError``: ``'tau_s: ...'``); a reason without it gets it in front.
    """
    if not field or reason.startswith(f'{field}:'):
        return reason
    return f'{field}: {reason}'


#: The node as a component (``nv-container``, entry point group ``nv_bridge.components``).
COMPONENT = Component(SequencerNode, PROGRAM, DESCRIPTION, PARAMETERS)


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run nv_sequencer nv-sequencer``."""
    return run_component(COMPONENT, args)


if __name__ == '__main__':
    sys.exit(main())
