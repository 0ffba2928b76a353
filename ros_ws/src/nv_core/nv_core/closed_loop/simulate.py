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

r"""
The closed loop as it runs in the nodes, ROS-free: sensor, filter, controller, batch by batch.

:func:`simulate_loop` is the harness of the loop's benchmarks and the engine of
``python -m nv_core.closed_loop simulate`` (:mod:`~nv_core.closed_loop.cli`). Every batch is
what the three nodes do with it, in their order, with no ROS and no wall clock:

1. the simulated backend runs the armed program (:meth:`SimulatedSensor.run
   <nv_core.simulation.SimulatedSensor.run>`: the program's shots, the true temperature of
   the trajectory at the batch's lab time, the exact readout);
2. the estimator adds the batch to its filter (:meth:`TemperatureFilter.update
   <nv_core.inference.TemperatureFilter.update>` with the program that ran, the batch's lab
   end and span) and publishes the summary (every batch: ``publish_period_s`` 0);
3. the sequencer gives the summary to its controller (:meth:`LoopController.on_estimate
   <nv_core.closed_loop.LoopController.on_estimate>`, ``now_s`` = the batch's lab end) and
   publishes the program it returns, idle stretched to the duty ceilings as the node does
   (:func:`~nv_core.simulation.apply_limits`, ``'stretch'``); the backend arms it for the
   next batch (a program it refuses is counted in :attr:`LoopRun.rejected`, the running one
   kept, as the node's fallback does).

The defaults are the nodes' defaults: the estimator's filter (:data:`ESTIMATOR_DEFAULTS`:
prior [295, 315] K, 1024 grid points, no drift, 95 % credible level, jump after 2 flagged
batches, a scheduled jump hypothesis at least every 2 s), the sequencer's target
(``protocol`` ``auto``, :func:`default_target`: the largest information rate for the
overhead, 50 ns pulses, no dose floor, 1000 shots, working point 305 K) and its loop
(:class:`~nv_core.closed_loop.LoopConfig` of that target: the defaults of the node's
``loop_config``, a check block every 2 s while tracking), and the simulated backend's
(:class:`BackendLimits <nv_core.simulation.BackendLimits>` with its program rate on the lab
clock, no imperfections, a constant or stepped true temperature). The sensor draws every
random number from ``numpy.random.default_rng(seed)``.

What a run counts (:class:`LoopRun`)
------------------------------------
- ``locked_at_s``: the lab end of the first batch after whose estimate the controller is in
  ``tracking`` (``None`` if never);
- ``widened``: filter updates whose :class:`~nv_core.inference.UpdateReport` has ``widened``
  (a jump: the filter went back to its prior and replayed the excursion);
- ``relocalised``: controller transitions ``tracking`` -> ``localising`` (a lost lock);
- ``handovers``: transitions ``localising`` -> ``tracking``, each a :class:`HandOver`;
  ``alias_handovers`` those that are **alias hand-overs**: the estimate that made it puts
  more than :data:`ALIAS_SECOND_MODE` (1e-3) of its probability outside its main mode
  (``modes`` > 1 and 1 - ``main_mode_probability`` > 1e-3), or the true temperature at
  that lab time lies outside the fringe window of the target program handed over to (the
  loop then tracks a fringe that does not hold the truth). A truth merely outside the
  credible interval (5 % of honest hand-overs at the 95 % level) is not an alias; it is
  recorded in :attr:`HandOver.outside_credible`.
"""

from dataclasses import dataclass
import functools
import inspect
import math
import numbers
from typing import Any, Callable, Dict, Mapping, NamedTuple, Optional, Tuple, Union

import numpy as np
from nv_core.closed_loop.config import LoopConfig
from nv_core.closed_loop.controller import LoopController, STATES
from nv_core.errors import NVCoreError, OptionError, UnknownOptionError
from nv_core.inference import DEFAULT_GRID_POINTS, PosteriorSummary, TemperatureFilter
from nv_core.inference import UpdateReport
from nv_core.library import split_overhead, target_program
from nv_core.parameters import DEFAULT_OVERHEAD_S, T_TARGET_K
from nv_core.programs import DEFAULT_SHOTS, PulseProgram
from nv_core.simulation import (apply_limits, BackendLimits, Batch, ConstantTrajectory,
                                Imperfections, SimulatedSensor, StepTrajectory,
                                TemperatureTrajectory)

__all__ = ['ALIAS_SECOND_MODE', 'default_target', 'DEFAULT_LAB_S', 'ESTIMATOR_DEFAULTS',
           'FINAL_KEYS', 'HandOver', 'LoopRun', 'LoopStep', 'ROW_FIELDS', 'RUN_KEYS',
           'simulate_loop']

#: The estimator node's filter defaults (``nv_bridge.streams.FILTER_DEFAULTS``; a test
#: keeps them equal).
ESTIMATOR_DEFAULTS: Dict[str, Any] = {
    'prior_low_k': 295.0, 'prior_high_k': 315.0, 'grid_points': DEFAULT_GRID_POINTS,
    'drift_k2_per_s': 0.0, 'credible_level': 0.95, 'jump_batches': 2, 'jump_scan_s': 2.0}
#: Lab time of a run by default [s].
DEFAULT_LAB_S = 10.0
#: Probability outside the main mode above which a hand-over is an alias hand-over.
ALIAS_SECOND_MODE = 1e-3
#: Keys of :meth:`LoopRun.to_dict` (the command's JSON object), in order.
RUN_KEYS = ('locked_at_s', 'state', 'final', 'truth_end_k', 'batches', 'widened',
            'relocalised', 'alias_handovers')
#: Keys of ``final``: the last estimate.
FINAL_KEYS = ('mean_k', 'std_k', 'credible_low_k', 'credible_high_k', 'modes',
              'main_mode_probability')
#: Columns of :attr:`LoopRun.rows` (``record=True``): one entry per batch.
ROW_FIELDS = ('lab_end_s', 'truth_k', 'shots', 'mean_k', 'std_k', 'credible_low_k',
              'credible_high_k', 'modes', 'main_mode_probability', 'predictive_z', 'flagged',
              'widened', 'state', 'stage', 'new_program', 'protocol', 'depth', 'tau_s',
              'working_point_k')
#: Keyword options of :class:`~nv_core.inference.TemperatureFilter`.
_FILTER_OPTIONS = tuple(name for name, p in inspect.signature(
    TemperatureFilter.__init__).parameters.items() if name != 'self'
    and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


class HandOver(NamedTuple):
    """One hand-over localising -> tracking: the estimate, the truth, the target's window."""

    lab_time_s: float
    truth_k: float
    mean_k: float
    credible_low_k: float
    credible_high_k: float
    modes: int
    main_mode_probability: float
    window_low_k: float
    window_high_k: float
    outside_credible: bool
    alias: bool


class LoopStep(NamedTuple):
    """What the ``on_batch`` hook of :func:`simulate_loop` sees after each batch."""

    index: int
    batch: Batch
    program: PulseProgram
    report: UpdateReport
    estimate: PosteriorSummary
    previous_state: str
    controller: LoopController
    new_program: Optional[PulseProgram]


@dataclass(frozen=True)
class LoopRun:
    """
    The outcome of :func:`simulate_loop` (see the module docstring for what is counted).

    Attributes
    ----------
    locked_at_s
        Lab end [s] of the first batch after which the controller is tracking, or None.
    state
        The controller's state at the end (``'localising'`` or ``'tracking'``).
    final
        The last estimate: :data:`FINAL_KEYS` of its summary.
    truth_end_k
        The true temperature at the end of the run's lab time [K].
    batches, widened, relocalised, alias_handovers
        Batches run; filter widenings; lost locks; alias hand-overs.
    handovers
        Every hand-over, in order.
    shots
        Shots run.
    shots_to_lock
        Shots run up to and including the locking batch (None if never locked).
    lab_time_s
        Lab time at the end [s] (the last batch's end).
    rejected
        Programs the backend refused (the running program was kept).
    stopped_early
        Whether ``stop_after_tracking_s``, ``max_batches`` or ``on_batch`` ended the run
        before ``lab_s``.
    rows
        With ``record=True``: :data:`ROW_FIELDS` -> one numpy array each (a batch per
        entry); ``state`` holds indices into :data:`~nv_core.closed_loop.STATES`, ``stage``
        -1 while tracking, ``protocol`` strings.

    """

    locked_at_s: Optional[float]
    state: str
    final: Dict[str, float]
    truth_end_k: float
    batches: int
    widened: int
    relocalised: int
    alias_handovers: int
    handovers: Tuple[HandOver, ...]
    shots: int
    shots_to_lock: Optional[int]
    lab_time_s: float
    rejected: int
    stopped_early: bool
    rows: Optional[Dict[str, np.ndarray]] = None

    def to_dict(self) -> Dict[str, Any]:
        """Return the JSON object of ``python -m nv_core.closed_loop simulate`` (RUN_KEYS)."""
        return {key: (dict(self.final) if key == 'final' else getattr(self, key))
                for key in RUN_KEYS}


# --------------------------------------------------------------------------- defaults
@functools.lru_cache(maxsize=16)
def default_target(t_ovh_s: float = DEFAULT_OVERHEAD_S, shots: int = DEFAULT_SHOTS,
                   operating_temperature_k: float = T_TARGET_K) -> PulseProgram:
    """
    Return the sequencer's default target for an overhead: ``protocol`` ``auto``.

    :func:`nv_core.library.target_program` with the overhead split by
    :func:`~nv_core.library.split_overhead` (2.3 us: the node's t_init 2 us, t_read 0.3 us),
    the node's pulse duration and dose floor, ``shots`` and the working point. Cached (the
    choice takes about a second).
    """
    t_init, t_read, t_dead = split_overhead(t_ovh_s)
    program, _ = target_program('auto', t_init_s=t_init, t_read_s=t_read, t_dead_s=t_dead,
                                shots=shots, operating_temperature_k=operating_temperature_k)
    return program


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(
            value):
        raise OptionError(f'{name}: expected a finite number, got {value!r}')
    return float(value)


def _integer(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise OptionError(f'{name}: expected an integer >= {low}, got {value!r}')
    return int(value)


def _inside(name: str, value: float, low: float, high: float) -> float:
    if not low <= value <= high:
        raise OptionError(f'{name}: {value!r} K lies outside the prior [{low:g}, {high:g}] K')
    return value


def _filter_settings(filter_options: Optional[Mapping[str, Any]]) -> Dict[str, Any]:
    settings = dict(ESTIMATOR_DEFAULTS)
    if filter_options is not None:
        if not isinstance(filter_options, Mapping):
            raise OptionError('filter_options: expected a mapping of TemperatureFilter '
                              'options')
        unknown = sorted(set(filter_options) - set(_FILTER_OPTIONS))
        if unknown:
            raise UnknownOptionError(f'filter_options: unknown {unknown}; expected some of '
                                     f'{list(_FILTER_OPTIONS)}')
        settings.update(filter_options)
    return settings


def _loop_config(config, target, shots, t_ovh_s, loop_options) -> LoopConfig:
    if config is not None:
        if not isinstance(config, LoopConfig):
            raise OptionError(f'config: expected a LoopConfig, got {type(config).__name__}')
        given = [name for name, value in (('target', target), ('shots', shots),
                                          ('t_ovh_s', t_ovh_s), ('loop_options', loop_options))
                 if value is not None]
        if given:
            raise OptionError(f'{given[0]}: not with config (the config holds the target '
                              'and the loop options)')
        return config
    if target is None:
        shots = DEFAULT_SHOTS if shots is None else _integer('shots', shots, 1)
        ovh = DEFAULT_OVERHEAD_S if t_ovh_s is None else _real('t_ovh_s', t_ovh_s)
        if ovh < 0.0:
            raise OptionError(f't_ovh_s: expected >= 0 s, got {t_ovh_s!r}')
        target = default_target(ovh, shots)
    else:
        if not isinstance(target, PulseProgram):
            raise OptionError(f'target: expected a PulseProgram, got {type(target).__name__}')
        if t_ovh_s is not None:
            raise OptionError('t_ovh_s: only for the default target (a target program '
                              'carries its timing)')
        if shots is not None:
            target = target.replace(shots=_integer('shots', shots, 1))
    options = {} if loop_options is None else dict(loop_options)
    if 'target' in options:
        raise OptionError('loop_options: the target is passed as target=')
    try:
        return LoopConfig(target, **options)
    except TypeError as error:
        raise UnknownOptionError(f'loop_options: {error}') from None


def _trajectory(truth_k, step_at_s, step_to_k, low: float,
                high: float) -> TemperatureTrajectory:
    if isinstance(truth_k, TemperatureTrajectory):
        if step_at_s is not None or step_to_k is not None:
            raise OptionError('step_at_s: not with a trajectory as truth_k')
        return truth_k
    truth = _inside('truth_k', _real('truth_k', truth_k), low, high)
    if (step_at_s is None) != (step_to_k is None):
        raise OptionError('step_at_s, step_to_k: expected both (a step) or neither')
    if step_at_s is None:
        return ConstantTrajectory(truth)
    at = _real('step_at_s', step_at_s)
    if at < 0.0:
        raise OptionError(f'step_at_s: expected >= 0 s, got {step_at_s!r}')
    to = _inside('step_to_k', _real('step_to_k', step_to_k), low, high)
    return StepTrajectory(truth, at, to)


# --------------------------------------------------------------------------- the loop
def simulate_loop(truth_k: Union[float, TemperatureTrajectory], *,
                  seed: Union[int, np.random.SeedSequence, np.random.Generator],
                  lab_s: float = DEFAULT_LAB_S, shots: Optional[int] = None,
                  t_ovh_s: Optional[float] = None, step_at_s: Optional[float] = None,
                  step_to_k: Optional[float] = None, target: Optional[PulseProgram] = None,
                  config: Optional[LoopConfig] = None,
                  loop_options: Optional[Mapping[str, Any]] = None,
                  filter_options: Optional[Mapping[str, Any]] = None,
                  limits: Optional[BackendLimits] = None,
                  imperfections: Optional[Imperfections] = None, localise: bool = True,
                  posterior: bool = False, stop_after_tracking_s: Optional[float] = None,
                  max_batches: Optional[int] = None, record: bool = False,
                  on_batch: Optional[Callable[[LoopStep], Any]] = None) -> LoopRun:
    """
    Run the closed loop (sensor, filter, controller) for ``lab_s`` of lab time.

    See the module docstring for the loop and what is counted. Batches run while the
    sensor's lab clock is below ``lab_s`` (the last one may end after it).

    Parameters
    ----------
    truth_k
        The true temperature [K] (inside the filter's prior), or any
        :class:`~nv_core.simulation.TemperatureTrajectory`.
    seed
        Seed of ``numpy.random.default_rng`` (an int >= 0, a ``SeedSequence``), or a
        ``Generator``: the sensor's every random number.
    lab_s
        Lab time of the run [s] (> 0).
    shots, t_ovh_s
        Shots per batch and per-shot overhead t_init + t_read + t_dead [s] of the default
        target (:func:`default_target`; defaults 1000 and 2.3 us, the nodes'). ``shots``
        also replaces the shots of a given ``target``.
    step_at_s, step_to_k
        A step of the true temperature to ``step_to_k`` [K] at lab time ``step_at_s`` [s]
        (both or neither).
    target
        The target program instead of the default one.
    config
        The loop's whole configuration (then no ``target``, ``shots``, ``t_ovh_s``,
        ``loop_options``).
    loop_options
        Keyword options of :class:`~nv_core.closed_loop.LoopConfig` besides the target.
    filter_options
        Options of :class:`~nv_core.inference.TemperatureFilter` over
        :data:`ESTIMATOR_DEFAULTS` (unknown keys are refused).
    limits, imperfections
        The backend's limits (default :class:`~nv_core.simulation.BackendLimits`; its
        program rate is counted on the lab clock) and the sample's imperfections.
    localise
        Start with the localisation (the sequencer's ``localise``; False: on the target).
    posterior
        Also pass the filter's posterior to the controller,
        ``on_estimate(estimate, now_s, posterior=(x, mass))`` (:meth:`TemperatureFilter.masses
        <nv_core.inference.TemperatureFilter.masses>`), which the localisation by experiment
        design uses; False (default): the estimate only, as the sequencer node gets it.
    stop_after_tracking_s
        End the run once the controller has been tracking for this lab time [s] without a
        lost lock (None: run to ``lab_s``).
    max_batches
        End the run after this many batches (None: no limit).
    record
        Keep one row per batch in :attr:`LoopRun.rows` (:data:`ROW_FIELDS`).
    on_batch
        Called with a :class:`LoopStep` after each batch (after the new program is armed);
        a true return value ends the run.

    Returns
    -------
    LoopRun

    Raises
    ------
    OptionError
        A bad argument (the message names it), e.g. a truth outside the prior.

    """
    # The cheap checks first: the default target takes about a second to choose.
    settings = _filter_settings(filter_options)
    low = _real('prior_low_k', settings.pop('prior_low_k'))
    high = _real('prior_high_k', settings.pop('prior_high_k'))
    if not 0.0 < low < high:
        raise OptionError(f'prior_low_k, prior_high_k: expected 0 < low < high, got '
                          f'[{low!r}, {high!r}] K')
    trajectory = _trajectory(truth_k, step_at_s, step_to_k, low, high)
    end_s = _real('lab_s', lab_s)
    if not end_s > 0.0:
        raise OptionError(f'lab_s: expected > 0 s, got {lab_s!r}')
    hold_s = None
    if stop_after_tracking_s is not None:
        hold_s = _real('stop_after_tracking_s', stop_after_tracking_s)
        if hold_s < 0.0:
            raise OptionError(f'stop_after_tracking_s: expected >= 0 s, got {hold_s!r}')
    most = None if max_batches is None else _integer('max_batches', max_batches, 1)
    if on_batch is not None and not callable(on_batch):
        raise OptionError('on_batch: expected a callable')
    if limits is None:
        limits = BackendLimits()
    elif not isinstance(limits, BackendLimits):
        raise OptionError(f'limits: expected BackendLimits, got {type(limits).__name__}')
    try:
        rng = np.random.default_rng(seed)
    except (TypeError, ValueError) as error:
        raise OptionError(f'seed: expected an integer >= 0 or a numpy Generator, got '
                          f'{seed!r} ({error})') from None
    cfg = _loop_config(config, target, shots, t_ovh_s, loop_options)
    settings.setdefault('params', cfg.params)
    filt = TemperatureFilter(low, high, **settings)
    sensor = SimulatedSensor(trajectory, rng, params=cfg.params, limits=limits,
                             imperfections=imperfections,
                             clock=lambda: sensor.lab_time_s)
    return _Loop(sensor, filt, LoopController(cfg), limits).run(
        end_s, localise=bool(localise), posterior=bool(posterior), hold_s=hold_s, most=most,
        record=bool(record), on_batch=on_batch)


class _Loop:
    """One run's state: the three parts and the counts."""

    def __init__(self, sensor: SimulatedSensor, filt: TemperatureFilter,
                 ctrl: LoopController, limits: BackendLimits) -> None:
        self.sensor, self.filt, self.ctrl = sensor, filt, ctrl
        # The sequencer never publishes what the backend would reject: idle stretched to
        # the duty ceilings (its own copy of the backend's limits, policy 'stretch').
        self.stretch = BackendLimits(max_depth=limits.max_depth,
                                     optical_duty_max=limits.optical_duty_max,
                                     microwave_duty_max=limits.microwave_duty_max,
                                     on_duty_violation='stretch')
        self.rejected = 0

    def arm(self, program: PulseProgram) -> None:
        try:
            self.sensor.arm(apply_limits(program, self.stretch).program)
        except NVCoreError:
            self.rejected += 1              # the backend keeps the running program

    def handover(self, est: PosteriorSummary, now: float) -> HandOver:
        truth = self.sensor.trajectory.temperature_k(now)
        w_low, w_high = self.ctrl.window(self.ctrl.program)
        second = 1.0 - est.main_mode_probability if est.modes > 1 else 0.0
        outside = not est.credible_low_k <= truth <= est.credible_high_k
        alias = second > ALIAS_SECOND_MODE or not w_low <= truth <= w_high
        return HandOver(now, truth, est.mean_k, est.credible_low_k, est.credible_high_k,
                        int(est.modes), est.main_mode_probability, w_low, w_high, outside,
                        alias)

    def run(self, end_s: float, *, localise: bool, posterior: bool, hold_s: Optional[float],
            most: Optional[int], record: bool,
            on_batch: Optional[Callable[[LoopStep], Any]]) -> LoopRun:
        sensor, filt, ctrl = self.sensor, self.filt, self.ctrl
        self.arm(ctrl.start(0.0) if localise else ctrl.start_tracking(0.0))
        if sensor.armed is None:
            raise OptionError('target: the backend refused the first program (limits)')
        locked_at = shots_to_lock = None
        tracking_since = 0.0 if ctrl.state == 'tracking' else None
        batches = shots = widened = relocalised = 0
        handovers = []
        rows = [] if record else None
        est = None
        stopped = False
        while sensor.lab_time_s < end_s:
            batch = sensor.run()
            program = sensor.armed.program
            now = batch.lab_end_s
            report = filt.update(program, batch.histogram, lab_time_end_s=now,
                                 lab_span_s=now - batch.lab_start_s)
            est = filt.summary()
            before = ctrl.state
            if posterior:
                new = ctrl.on_estimate(est, now, posterior=filt.masses())
            else:
                new = ctrl.on_estimate(est, now)
            state = ctrl.state
            batches += 1
            shots += batch.shots
            widened += report.widened
            if state != before:
                if state == 'tracking':
                    handovers.append(self.handover(est, now))
                    tracking_since = now
                elif before == 'tracking':
                    relocalised += 1
                    tracking_since = None
            if locked_at is None and state == 'tracking':
                locked_at, shots_to_lock = now, shots
            if rows is not None:
                rows.append((now, batch.true_temperature_k, batch.shots, est.mean_k,
                             est.std_k, est.credible_low_k, est.credible_high_k, est.modes,
                             est.main_mode_probability, report.predictive_z, report.flagged,
                             report.widened, STATES.index(state),
                             -1 if ctrl.stage is None else ctrl.stage, new is not None,
                             program.protocol, program.depth, program.tau_s,
                             program.operating_temperature_k))
            if new is not None:
                self.arm(new)
            if on_batch is not None and on_batch(LoopStep(batches - 1, batch, program, report,
                                                          est, before, ctrl, new)):
                stopped = True
                break
            if (hold_s is not None and tracking_since is not None
                    and now - tracking_since >= hold_s) or (most is not None
                                                            and batches >= most):
                stopped = sensor.lab_time_s < end_s
                break
        final = {key: est.as_dict()[key] for key in FINAL_KEYS}
        final['modes'] = int(final['modes'])
        end = sensor.lab_time_s
        return LoopRun(locked_at_s=locked_at, state=ctrl.state, final=final,
                       truth_end_k=sensor.trajectory.temperature_k(end), batches=batches,
                       widened=widened, relocalised=relocalised,
                       alias_handovers=sum(h.alias for h in handovers),
                       handovers=tuple(handovers), shots=shots, shots_to_lock=shots_to_lock,
                       lab_time_s=end, rejected=self.rejected, stopped_early=stopped,
                       rows=None if rows is None else _columns(rows))


def _columns(rows) -> Dict[str, np.ndarray]:
    columns = list(zip(*rows)) if rows else [()] * len(ROW_FIELDS)
    out = {}
    for name, values in zip(ROW_FIELDS, columns):
        if name == 'protocol':
            out[name] = np.array(values, dtype=str)
        elif name in ('flagged', 'widened', 'new_program'):
            out[name] = np.array(values, dtype=bool)
        elif name in ('shots', 'modes', 'state', 'stage', 'depth'):
            out[name] = np.array(values, dtype=np.int64)
        else:
            out[name] = np.array(values, dtype=float)
    return out
