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
The decisions of the closed loop: track the estimate, localise the fringe.

A pure state machine, with no ROS and no clock of its own: the node (or a simulation) passes
every estimate of the temperature filter and the time ``now_s`` [s] at which it arrived
(any monotonic clock: the node's wall clock, or lab time in a simulation), and publishes the
program the controller returns. :class:`LoopController` holds the decision logic,
:class:`~nv_core.closed_loop.config.LoopConfig` its parameters; W below is the width of a
program's fringe window (:func:`~nv_core.closed_loop.fringe.fringe_window_k`).

Retune rule (state ``tracking``)
--------------------------------
With the target program centred at T_0 and the estimate's posterior mean m:

* **threshold**: retune when |m - T_0| > ``retune_fraction`` x W(T_0) (default 0.1 W);
* **hysteresis**: the retune goes to m itself (not to the threshold), so the offset restarts
  from 0 and the next retune needs a new move of more than the threshold from m, in either
  direction (a return half-way back does not re-trigger);
* **rate limit**: at most one new program per ``min_retune_interval_s`` (default 0.2 s) of
  the passed-in time; a retune that is due but too early is made at the first estimate after
  the interval (the reason says so);
* **off the mean**: a retune goes to the working point of :meth:`LoopController.working_point`
  (m itself once the window at m holds the estimate's reach; until then, after a hand-over
  off the mean, the running point is kept, and looked at again one interval later).

Check blocks (state ``tracking``)
---------------------------------
The target sees only its own fringe: far outside its window W (0.13 K for the sequencer's
``auto`` target at 305 K) its response hardly depends on T, and a jump of the temperature
by more than a few W moves each 1000-shot batch's predictive z by less than ~0.5 (often by
~0), which neither the CUSUM (slack 0.5) nor any detector of a useful false-alarm rate can
see from the target's batches alone (measured: a step from 305.3 to 301 or 314.5 K went
unseen for minutes, the estimate staying on the old fringe at +-2 mK). So every
``check_interval_s`` (2 s) the controller runs a **check block** of ``check_s`` (the rate
limit, 0.2 s) on a short-tau ladder stage (``check_stages``, cycled: stage 0, whose window
spans the search range, stage 2 and stage 4, windows of ~5 and ~1 K at 305 K: together
they leave few jumps that none of them sees) centred at the estimate, then returns to the
target (retuned if the estimate moved meanwhile). The block's batches go into the filter
like any other; under no jump they agree with the posterior, after a jump they move z by
up to ~0.9 per batch over ~80 batches, and the filter's scheduled jump hypotheses
(:mod:`nv_core.inference.jump`) find the jump and widen. The checks take 0.2 s of every
~2.2 s of tracking (9 % of the lab time, ~5 % of the sensitivity eta). While a block runs
the target stays the program the lost-lock and retune rules look at; a lost lock ends the
block.

Lost lock
---------
Tracking hands over to localisation when the estimate says the posterior is no longer inside
one fringe of the running program: its main mode holds less than ``lost_main_mode_probability``
(0.9) of the probability while ``modes`` > 1; or its ``credible_level`` interval is wider
than ``lost_width_fraction`` (1.25) x W (the filter widened back to its prior after a jump,
or was restarted); or its mean lies outside the program's fringe window (a jump).

Localisation (state ``localising``)
-----------------------------------
On each estimate that the rate limit lets through, with w the width of its credible
interval:

1. **hand-over**: if the posterior is unimodal (``modes`` == 1 or main-mode probability >=
   ``unimodal_probability``, 0.999: no second mode above 1e-3), w < ``handover_fraction``
   (0.75) x W_target, and the estimate's **reach** lies inside the target's window: the
   reach is the outer (99.9 %) interval of the estimate (``outer_low_k``,
   ``outer_high_k`` of :class:`~nv_core.inference.PosteriorSummary` and of the
   ``TemperatureEstimate`` message: where the truth lies but for 1e-3), or, for an
   estimate without it, the credible interval widened about its centre by
   ``handover_margin`` (1.68: a Gaussian's 95 % interval becomes its 99.9 % one) and
   clipped to the search range. Far from T_c the posterior is skewed (kappa(T) changes
   fast and the prior's edge cuts it), and the Gaussian widening misses its tail: in 60
   seeded truths at 295-298 K it handed over once with the truth beyond the window. The
   target is retuned at the estimate's mean if that window holds the reach, else at a
   working point off the mean whose window does (:meth:`LoopController.working_point`:
   far from T_c the window of the target retuned at T is lopsided about T, [T - 1.2,
   T + 2.5] K at 296 K, so a reach centred on T fits only once it is narrow: the lock
   at 295-297 K took 2.5-5 s before). When the posterior is passed in, at most
   ``handover_alias_probability`` (1e-3) of it may lie farther than W_target from the
   window's centre (beyond the target's neighbouring half fringes, where its aliases
   lie). Then switch to that target program (state ``tracking``), from any program;
2. **experiment design** (``localisation='design'`` and the posterior passed in,
   ``on_estimate(..., posterior=(x, mass))``): else run the candidate of most expected
   information per lab second (:func:`nv_core.closed_loop.design.choose_program`): Ramsey at
   each of :meth:`LoopConfig.design_taus` and the target, centred at the estimate's mean (at
   the posterior's densest point if it is not unimodal), over the block that runs until the
   next decision. Once the credible width would do for the hand-over but a second mode (or
   more than ``handover_alias_probability`` beyond one target window) still blocks it, the
   information weighed is about the fringe (T within one target window of the centre or
   beyond:
   :func:`~nv_core.closed_loop.design.information_nats` with labels), not about T:
   the few nats that remove a 1e-3 alias are worth less than the main mode's narrowing
   by the target, which would otherwise run on (seen: 6.7 s on one seed). The running
   program is kept if the choice is the same program (same protocol and tau) within
   ``retune_fraction`` x its W of the new centre. A fixed-tau Ramsey
   cannot tell its own aliases apart, so the information of a block that only repeats it
   saturates and the design moves to a tau that separates them: it never stays on a stage
   that learns nothing;
3. **the ladder** (``localisation='ladder'``, or no posterior: the ROS sequencer gets only
   the ``TemperatureEstimate`` summary today, so it climbs the ladder), the ladder of
   :mod:`nv_core.closed_loop.config` (Ramsey stages tau_k = tau_0 rho^k, then tau_max, each
   centred at the current estimate):

   a. **advance**: if unimodal and w < ``advance_fraction`` (0.5) x W of a longer stage
      (centred at the estimate) whose window holds the credible interval (far from T_c a
      stage's window is lopsided too: at 296.6 K stage 6's spans [T - 20, T + 2.1] K, and
      the part of the posterior beyond it becomes an alias of that stage), go to the
      longest such stage (stages may be skipped); at
      stage 0 main-mode probability >= ``first_stage_advance_probability`` (0.99) will do:
      its window spans the range, so a second mode there is inherited (after a lost lock
      or a restarted estimator: an alias of the target), and stage 0, the least
      informative, would take tens of seconds to remove it (seen: a restarted estimator's
      posterior at 0.99 kept the loop on stage 0);
   a'. **advance with several modes**: else, if not unimodal and the next stage's window
      (centred at the estimate) holds the estimate's outer interval, every mode, and the
      credible width is below ``advance_fraction`` of it, go to that stage (one at a time:
      see :meth:`_fitting_stage`);
   b. **step down**: else, if the posterior is not unimodal at a stage k > 0 whose window
      does not hold the outer interval, go to stage
      k - 1 (twice the window and the fringe period: a mode one period of stage k away sits
      half a period of stage k - 1 away, where z has the other sign), centred at the
      estimate; the ladder climbs again once the posterior is unimodal. Without it the
      ladder livelocked: a stage that inherits a second mode at one of its aliases (2 % in
      the runs of issue 19) keeps it for ever, and no rule left the stage;
   c. **recentre**: else, if the estimate has left the stage's centre by more than
      ``retune_fraction`` x W_stage, or the credible interval reaches beyond the stage's
      window (a lopsided window far from T_c: at 314.3 K stage 5's spans [T - 1.4, T +
      20] K, and a posterior moved 1.4 K down sat on its edge, where the stage learns
      nothing, for 8 s), rebuild the stage centred at the estimate (the retune rule);
   d. otherwise keep the stage running.

After a lost lock the localisation is re-entered at once: by the design's choice when the
posterior is passed in, else at the ladder's longest stage whose window the estimate already
fits into (rule a, stage 0 if none). Every new program (stage changes and recentring
included, the start-up program and the reaction to a lost lock excepted) respects the rate
limit. The hand-over threshold lies below the lost-lock one (0.75 W < 1.25 W, and 0.999
against 0.9 for the main mode), so the two states do not chatter.

The estimate is any object (or mapping) with the fields of
:class:`nv_core.inference.PosteriorSummary` that are used: ``mean_k``, ``credible_low_k``,
``credible_high_k``, ``modes``, ``main_mode_probability`` (the node passes a
``TemperatureEstimate`` message, or its dict). For a ramp of r K/s the filter needs a drift
D = :func:`nv_core.inference.recommended_drift_k2_per_s` (r, I), I the information rate of the
target; the sequencer, which knows the target, could set it. Under that drift the filter's
steady posterior is (2 D / I)^(1/4) wide (std): 0.017 K for the d = 10 target at 0.05 K/s,
which is why the hand-over fraction is 0.75 and not smaller.
"""

import bisect
import math
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
from nv_core.analysis import optimize_readout_phase
from nv_core.checks import option_error, real_number
from nv_core.closed_loop.config import LoopConfig
from nv_core.closed_loop.design import choose_program, DesignChoice
from nv_core.closed_loop.fringe import fringe_window_k, retune_program
from nv_core.errors import OptionError
from nv_core.programs import PulseProgram, ramsey, resonant_frequency_hz

#: States of :class:`LoopController`.
STATES = ('idle', 'localising', 'tracking')
#: Programs whose fringe windows are cached by a controller.
_WINDOW_CACHE = 64
#: Fixed-point steps of :meth:`LoopController.working_point` off the mean.
_WORKING_POINT_STEPS = 3


def _number(name: str, value: Any) -> float:
    return real_number(name, value, option_error)


# --------------------------------------------------------------------------- the estimate
_ESTIMATE_FIELDS = ('mean_k', 'credible_low_k', 'credible_high_k', 'modes',
                    'main_mode_probability')


_OUTER_FIELDS = ('outer_low_k', 'outer_high_k')


def _estimate(obj: Any) -> Dict[str, float]:
    out = {}
    for name in _OUTER_FIELDS:              # optional: NaN if absent or NaN
        value = obj.get(name) if isinstance(obj, dict) else getattr(obj, name, None)
        out[name] = math.nan if value is None or (
            isinstance(value, float) and math.isnan(value)) else _number(
                f'estimate.{name}', value)
    for name in _ESTIMATE_FIELDS:
        if isinstance(obj, dict):
            if name not in obj:
                raise OptionError(f'estimate: missing field {name!r}')
            value = obj[name]
        else:
            if not hasattr(obj, name):
                raise OptionError(f'estimate: missing field {name!r}')
            value = getattr(obj, name)
        out[name] = _number(f'estimate.{name}', value)
    return out


def _posterior(posterior: Any) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    if posterior is None:
        return None
    try:
        x, mass = posterior
        xs, ms = np.asarray(x, dtype=float), np.asarray(mass, dtype=float)
    except (TypeError, ValueError) as error:
        raise OptionError(f'posterior: expected (x, mass) arrays, got {posterior!r}') from error
    if xs.ndim != 1 or xs.shape != ms.shape or xs.size == 0 or not (
            np.all(np.isfinite(xs)) and np.all(np.isfinite(ms)) and np.all(ms >= 0.0)
            and ms.sum() > 0.0):
        raise OptionError('posterior: expected finite x [K] and masses >= 0 of one shape (n,) '
                          'with a positive sum')
    return xs, ms / ms.sum()


def _has_outer_interval(est: Dict[str, float]) -> bool:
    # Whether the estimate has an outer (99.9 %) interval that holds its credible interval
    # (not a message's default zeros; False for NaN).
    return (est['outer_low_k'] <= est['credible_low_k']
            and est['credible_high_k'] <= est['outer_high_k'])


# --------------------------------------------------------------------------- the controller
class LoopController:
    """
    The sequencer's closed-loop decisions (see the module docstring).

    Call :meth:`start` once, then :meth:`on_estimate` for every estimate; publish each
    program they return. ``state`` is ``'idle'``, ``'localising'`` or ``'tracking'``,
    ``stage`` the index of the running ladder stage (``None`` while tracking), ``program``
    the program last returned, ``reason`` why the last decision was taken (for the log),
    ``retunes`` the number of programs returned after the first, and ``handovers`` and
    ``lost_locks`` the hand-overs to tracking and the lost locks (tracking -> localising)
    since construction. With the design, ``stage``
    is the ladder stage of the longest ladder tau <= the running Ramsey's (the last stage
    while the target runs as a localisation program) and ``design`` the last
    :class:`~nv_core.closed_loop.design.DesignChoice` (``None`` before the first).
    """

    def __init__(self, config: LoopConfig) -> None:
        if not isinstance(config, LoopConfig):
            raise OptionError(f'config: expected a LoopConfig, got {type(config).__name__}')
        self.config = config
        self.taus = config.taus()
        self.design_taus = config.design_taus()
        self.design: Optional[DesignChoice] = None
        self._ramsey_phased: List[PulseProgram] = []
        self.state = 'idle'
        self.stage: Optional[int] = None
        self.program: Optional[PulseProgram] = None
        self.reason = 'not started'
        self.retunes = 0
        self.handovers = 0
        self.lost_locks = 0
        #: The target program being tracked (None outside tracking), the check blocks run,
        #: whether one runs now, since when, and when the last one ended (or tracking began).
        self.tracked: Optional[PulseProgram] = None
        self.checks = 0
        self.checking = False
        self._check_since_s = 0.0
        self._check_end_s = 0.0
        self._last_change_s: Optional[float] = None
        self._windows: Dict[str, Tuple[float, float]] = {}

    # ----------------------------------------------------------------- programs
    def target_at(self, temperature_k: float) -> PulseProgram:
        """Return the target program with its working point at ``temperature_k``."""
        temp = self.config.clip(temperature_k)
        if self.config.target_builder is not None:
            program = self.config.target_builder(temp)
            if not isinstance(program, PulseProgram):
                raise OptionError(f'target_builder: expected a PulseProgram, got '
                                  f'{type(program).__name__}')
            return program
        return retune_program(self.config.target, temp, self.config.params)

    def stage_at(self, stage: int, temperature_k: float) -> PulseProgram:
        """Return ladder stage ``stage`` (phase-optimised Ramsey) centred at ``temperature_k``."""
        return self.ramsey_at(self.taus[stage], temperature_k)

    def ramsey_at(self, tau_s: float, temperature_k: float) -> PulseProgram:
        """Return the phase-optimised Ramsey of ``tau_s`` with the stages' timing and shots."""
        cfg = self.config
        t = cfg.target
        shots = t.shots if cfg.stage_shots is None else cfg.stage_shots
        prog = ramsey(float(tau_s), 0.0, t_p_s=t.t_p_s, t_init_s=t.t_init_s,
                      t_read_s=t.t_read_s, t_dead_s=t.t_dead_s, t_dose_s=t.t_dose_s,
                      shots=shots, operating_temperature_k=cfg.clip(temperature_k),
                      params=cfg.params)
        return optimize_readout_phase(prog, cfg.params).program

    def window(self, program: PulseProgram) -> Tuple[float, float]:
        """Return :func:`fringe_window_k` of ``program`` (cached by content hash)."""
        key = program.content_hash()
        win = self._windows.get(key)
        if win is None:
            win = fringe_window_k(program, self.config.params)
            if len(self._windows) >= _WINDOW_CACHE:
                self._windows.pop(next(iter(self._windows)))
            self._windows[key] = win
        return win

    def width(self, program: PulseProgram) -> float:
        """Return the fringe-window width W [K] of ``program``."""
        low, high = self.window(program)
        return high - low

    # ----------------------------------------------------------------- decisions
    def start(self, now_s: float, estimate: Any = None) -> PulseProgram:
        """
        Start (or restart) with fringe localisation; return the first program.

        Without an ``estimate`` the ladder starts at stage 0 centred at the target's
        operating temperature; with one, at the longest stage the estimate fits into,
        centred at its mean.
        """
        now = _number('now_s', now_s)
        self.retunes = 0
        self._last_change_s = None
        self.tracked, self.checking = None, False
        if estimate is None:
            self.state, self.stage = 'localising', 0
            self.program = self.stage_at(0, self.config.target.operating_temperature_k)
            self.reason = (f'start: localising the fringe, stage 0 (Ramsey tau '
                           f'{self.taus[0]:.3g} s) at '
                           f'{self.program.operating_temperature_k:.4f} K')
        else:
            self._localise(_estimate(estimate), 'start')
        self._last_change_s = now
        return self.program

    def start_tracking(self, now_s: float) -> PulseProgram:
        """
        Start on the target at its operating temperature, without localisation.

        For a sensor known to sit within the target's fringe window (e.g. a restart at a
        known temperature); a lost lock still sends the loop to the localisation.
        """
        now = _number('now_s', now_s)
        self.retunes = 0
        self.state, self.stage, self.checking = 'tracking', None, False
        self.program = self.target_at(self.config.target.operating_temperature_k)
        self.tracked, self._check_end_s = self.program, now
        self.reason = (f'start: on the target at {self.program.operating_temperature_k:.4f} K '
                       '(no localisation)')
        self._last_change_s = now
        return self.program

    def on_estimate(self, estimate: Any, now_s: float, *,
                    posterior: Any = None) -> Optional[PulseProgram]:
        """
        Take one estimate arrived at ``now_s`` [s]; return a new program to publish, or None.

        ``estimate``: an object or mapping with the fields ``mean_k``, ``credible_low_k``,
        ``credible_high_k``, ``modes``, ``main_mode_probability``. ``posterior``: optionally
        the filter's posterior ``(x, mass)`` (grid points [K], cell probabilities:
        :meth:`nv_core.inference.TemperatureFilter.masses`), for the experiment design and the
        hand-over's alias check; without it the localisation climbs the ladder. Raises
        :class:`~nv_core.errors.OptionError` for a missing or non-finite field or a bad
        posterior (the state unchanged) and before :meth:`start`.
        """
        if self.state == 'idle':
            raise OptionError('on_estimate: call start() first')
        now = _number('now_s', now_s)
        est = _estimate(estimate)
        post = _posterior(posterior)
        if self.state == 'tracking':
            return self._track(est, now, post)
        return self._climb(est, now, post)

    def _rate_ok(self, now: float) -> bool:
        last = self._last_change_s
        return last is None or now < last or now - last >= self.config.min_retune_interval_s

    def _publish(self, program: PulseProgram, now: float, reason: str) -> PulseProgram:
        self.program = program
        self.reason = reason
        self.retunes += 1
        self._last_change_s = now
        return program

    def _unimodal(self, est: Dict[str, float]) -> bool:
        return est['modes'] <= 1 or (
            est['main_mode_probability'] >= self.config.unimodal_probability)

    def _track(self, est: Dict[str, float], now: float,
               post: Optional[Tuple[np.ndarray, np.ndarray]]) -> Optional[PulseProgram]:
        cfg = self.config
        prog = self.tracked
        low, high = self.window(prog)
        width = high - low
        credible = est['credible_high_k'] - est['credible_low_k']
        mean = est['mean_k']
        lost = None
        if est['modes'] > 1 and est['main_mode_probability'] < cfg.lost_main_mode_probability:
            lost = (f'{int(est["modes"])} modes, main mode '
                    f'{est["main_mode_probability"]:.3f} < {cfg.lost_main_mode_probability}')
        elif credible > cfg.lost_width_fraction * width:
            lost = (f'credible width {credible:.4g} K > {cfg.lost_width_fraction} x fringe '
                    f'window {width:.4g} K')
        elif not low <= mean <= high:
            lost = f'estimate {mean:.4f} K outside the fringe window [{low:.4f}, {high:.4f}] K'
        if lost is not None:
            self.lost_locks += 1
            self.tracked, self.checking = None, False
            self._localise(est, f'lost lock ({lost})', post)
            self.retunes += 1
            self._last_change_s = now
            return self.program
        offset = mean - prog.operating_temperature_k
        threshold = cfg.retune_fraction * width
        if self.checking or self._check_due(now):
            return self._check(est, now, offset, threshold)
        if abs(offset) <= threshold:
            self.reason = (f'tracking: offset {offset:+.4g} K within {threshold:.4g} K')
            return None
        if not self._rate_ok(now):
            wait = cfg.min_retune_interval_s - (now - self._last_change_s)
            self.reason = (f'tracking: retune due (offset {offset:+.4g} K) but rate-limited '
                           f'for {wait:.3g} s')
            return None
        new, _ = self.working_point(est)
        moved = new.operating_temperature_k - prog.operating_temperature_k
        if abs(moved) <= threshold:
            # Off the mean on purpose (the window of the target at the mean would not hold
            # the credible interval yet): kept, and looked at again after the interval.
            self._last_change_s = now
            self.reason = (f'tracking: offset {offset:+.4g} K, working point '
                           f'{prog.operating_temperature_k:.4f} K kept (its window holds '
                           'the credible interval, the one at the mean would not)')
            return None
        self.tracked = new
        return self._publish(new, now, f'retune: offset {offset:+.4g} K > {threshold:.4g} K '
                             f'({cfg.retune_fraction} x window {width:.4g} K); working point '
                             f'{prog.operating_temperature_k:.4f} -> '
                             f'{new.operating_temperature_k:.4f} K')

    def _holds_modes(self, est: Dict[str, float], program: PulseProgram) -> bool:
        # Whether the window of ``program`` holds the estimate's outer (99.9 %) interval,
        # every mode (False without it): the stage tells them apart, no need to step down.
        low, high = self.window(program)
        return (_has_outer_interval(est)
                and low < est['outer_low_k'] and est['outer_high_k'] < high)

    def _check_due(self, now: float) -> bool:
        interval = self.config.check_interval_s
        return interval > 0.0 and self._rate_ok(now) and (
            now - self._check_end_s >= interval or now < self._check_end_s)

    def _check(self, est: Dict[str, float], now: float, offset: float,
               threshold: float) -> Optional[PulseProgram]:
        # Start a check block, keep it running, or end it with the target (retuned at the
        # working point if the estimate moved beyond the threshold meanwhile).
        cfg = self.config
        if not self.checking:
            stages = cfg.check_stages
            stage = stages[self.checks % len(stages)]
            self.checks += 1
            self.checking, self._check_since_s = True, now
            check = self.stage_at(stage, est['mean_k'])
            return self._publish(check, now, f'check: stage {stage} (Ramsey tau '
                                 f'{self.taus[stage]:.3g} s, window {self.width(check):.4g} '
                                 f'K) at {check.operating_temperature_k:.4f} K for '
                                 f'{cfg.check_block_s():.3g} s')
        ran = now - self._check_since_s
        if 0.0 <= ran < cfg.check_block_s() or not self._rate_ok(now):
            self.reason = f'tracking: check block running ({ran:.3g} s)'
            return None
        self.checking, self._check_end_s = False, now
        target = self.tracked
        if abs(offset) > threshold:
            new, _ = self.working_point(est)
            if abs(new.operating_temperature_k - target.operating_temperature_k) > threshold:
                target = new
        self.tracked = target
        return self._publish(target, now, f'check done: back to the target at '
                             f'{target.operating_temperature_k:.4f} K (offset {offset:+.4g} K)')

    def _fitting_stage(self, est: Dict[str, float], above: int, *,
                       modes: bool = False) -> Optional[Tuple[int, PulseProgram]]:
        # The longest stage > above whose window (centred at the estimate) the credible
        # interval fits into (width < advance_fraction x W); windows shrink with the stage.
        # The window must also hold the interval: far from T_c a stage's window is lopsided
        # about its centre (at 296.6 K stage 6's spans [T - 20, T + 2.1] K), and a stage
        # whose window misses part of the posterior makes an alias of its own there. With
        # ``modes`` (a posterior of several modes) only the next stage, and its window must
        # hold the estimate's outer (99.9 %) interval, every mode: the stage's response is
        # monotonic over its window, so it tells the modes apart (an estimate without the
        # outer interval: None). One stage at a time: a posterior that kept batches of the
        # old temperature after an unseen jump (its modes the target's aliases, 0.1 K apart)
        # would fit the last stage at once, and only the short stages, whose batches the
        # filter's jump scan weighs, show it wrong (seen: alias hand-overs in 3 of 48 runs
        # of bench/bench_jump_steps.py when any stage could be skipped to).
        credible = est['credible_high_k'] - est['credible_low_k']
        if modes and not _has_outer_interval(est):
            return None           # the modes' reach unknown
        held = self._reach(est) if modes else (est['credible_low_k'], est['credible_high_k'])
        found = None
        for k in range(above + 1, min(above + 2, len(self.taus)) if modes else len(self.taus)):
            prog = self.stage_at(k, est['mean_k'])
            low, high = self.window(prog)
            if (credible < self.config.advance_fraction * (high - low)
                    and low < held[0] and held[1] < high):
                found = (k, prog)
            else:
                break
        return found

    def _localise(self, est: Dict[str, float], why: str,
                  post: Optional[Tuple[np.ndarray, np.ndarray]] = None) -> None:
        self.state = 'localising'
        if self._designing(post):
            prog, text = self._design(est, post)
            self.program = prog
            self.reason = f'{why}: localising the fringe, {text}'
            return
        found = self._fitting_stage(est, -1) if self._unimodal(est) else None
        stage, prog = found if found is not None else (0, self.stage_at(0, est['mean_k']))
        self.stage, self.program = stage, prog
        self.reason = (f'{why}: localising the fringe, stage {stage} (Ramsey tau '
                       f'{self.taus[stage]:.3g} s) at {prog.operating_temperature_k:.4f} K')

    def _designing(self, post: Optional[Tuple[np.ndarray, np.ndarray]]) -> bool:
        return self.config.localisation == 'design' and post is not None

    # ----------------------------------------------------------------- design
    def _centre(self, est: Dict[str, float], x: np.ndarray, mass: np.ndarray) -> float:
        # The estimate's mean, or the posterior's densest point if it is not unimodal.
        if self._unimodal(est):
            return est['mean_k']
        width = np.gradient(x) if x.size > 1 else np.ones(1)
        return float(x[int(np.argmax(mass / np.maximum(width, 1e-300)))])

    def design_candidates(self, centre_k: float) -> Tuple[PulseProgram, ...]:
        """
        Return the design's candidates at ``centre_k``: Ramsey at each design tau, the target.

        For speed each Ramsey keeps the readout phase optimised once per tau (at the first
        centre; :meth:`ramsey_at` rebuilds the chosen one with its phase re-optimised): the
        optimum moves only with the slow T-dependence of the decay, which leaves the
        information of a candidate unchanged to the design's purpose.
        """
        centre = self.config.clip(centre_k)
        if not self._ramsey_phased:
            self._ramsey_phased = [self.ramsey_at(tau, centre) for tau in self.design_taus]
        mw = resonant_frequency_hz(centre, self.config.params)
        return tuple(p.replace(operating_temperature_k=centre, mw_frequency_hz=mw)
                     for p in self._ramsey_phased) + (self.target_at(centre),)

    def _design(self, est: Dict[str, float], post: Tuple[np.ndarray, np.ndarray]
                ) -> Tuple[PulseProgram, str]:
        cfg = self.config
        x, mass = post
        centre = cfg.clip(self._centre(est, x, mass))
        candidates = self.design_candidates(centre)
        # Narrow enough for the target but not alias-free: weigh the information about
        # which fringe holds T (within one target window of the centre, or beyond), the
        # question the hand-over waits for, not about T within the main mode.
        # Narrow enough: the credible width would do; blocked: a second mode, the reach
        # (the outer interval holds a remote mode or a long tail) or the mass beyond one
        # target window.
        w_target = self.width(candidates[-1])
        credible = est['credible_high_k'] - est['credible_low_k']
        fringe = credible < cfg.handover_fraction * w_target and not (
            self._unimodal(est) and self._fits_target(est, candidates[-1])
            and self._alias_mass(post, centre, w_target) <= cfg.handover_alias_probability)
        goal = 'the fringe' if fringe else 'T'

        def beyond(points: np.ndarray) -> np.ndarray:
            return (np.abs(points - centre) > w_target).astype(np.int64)

        choice = choose_program(x, mass, candidates, cfg.params, horizon_s=cfg.horizon_s(),
                                labels=beyond if fringe else None)
        if fringe and not choice.best.information_nats > 0.0:
            goal = 'T'
            choice = choose_program(x, mass, candidates, cfg.params,
                                    horizon_s=cfg.horizon_s())
        self.design = choice
        best = choice.best
        prog = best.program
        if prog.protocol == 'ramsey':
            prog = self.ramsey_at(prog.tau_s, prog.operating_temperature_k)
            self.stage = max(bisect.bisect_right(self.taus, prog.tau_s * (1 + 1e-9)) - 1, 0)
            what = f'Ramsey tau {prog.tau_s:.3g} s'
        else:
            self.stage = len(self.taus) - 1
            what = 'the target'
        return prog, (f'design: {what} at {prog.operating_temperature_k:.4f} K '
                      f'({best.information_nats:.3g} nats about {goal} in '
                      f'{best.lab_time_s:.3g} s, {best.rate_nats_per_s:.3g} nats/s)')

    def _same_program(self, new: PulseProgram) -> bool:
        old = self.program
        if old.protocol != new.protocol or old.tau_s != new.tau_s or old.depth != new.depth:
            return False
        offset = new.operating_temperature_k - old.operating_temperature_k
        return abs(offset) <= self.config.retune_fraction * self.width(old)

    # ----------------------------------------------------------------- hand-over
    def _reach(self, est: Dict[str, float]) -> Tuple[float, float]:
        # Where the truth may lie but for 1e-3: the outer (99.9 %) interval if the estimate
        # has it (and it holds the credible interval: not a message's default zeros), else
        # the credible interval widened by handover_margin about its centre and clipped to
        # the search range (the prior: no probability lies beyond it).
        if _has_outer_interval(est):
            return est['outer_low_k'], est['outer_high_k']
        cfg = self.config
        centre = 0.5 * (est['credible_high_k'] + est['credible_low_k'])
        reach = 0.5 * cfg.handover_margin * (est['credible_high_k'] - est['credible_low_k'])
        return max(centre - reach, cfg.search_low_k), min(centre + reach, cfg.search_high_k)

    def _fits_target(self, est: Dict[str, float], target: PulseProgram) -> bool:
        # The credible interval is narrower than handover_fraction x W and the reach of the
        # estimate (:meth:`_reach`) inside the target's window (which need not be centred
        # on its working point: near the ends of the range kappa(T) changes and an extremum
        # can lie close to it).
        low, high = self.window(target)
        credible = est['credible_high_k'] - est['credible_low_k']
        reach_low, reach_high = self._reach(est)
        return (credible < self.config.handover_fraction * (high - low)
                and low < reach_low and reach_high < high)

    def working_point(self, est: Any) -> Tuple[PulseProgram, bool]:
        """
        Return the target for the estimate ``est`` and whether its window holds the estimate.

        The target retuned at the estimate's mean if its fringe window holds the credible
        interval widened by ``handover_margin`` (:meth:`_fits_target`); else the target
        retuned at a working point T_0 off the mean whose window is centred on that
        interval (far from T_c the window of the target retuned at T is lopsided about T:
        at 296 K it spans [T - 1.2, T + 2.5] K), found by the fixed point T_0 <- c - a(T_0),
        c the interval's centre and a(T_0) the window centre's offset from T_0, at most
        ``_WORKING_POINT_STEPS`` steps, the first that fits; failing all, the target at the
        mean (False).
        """
        est = est if isinstance(est, dict) else _estimate(est)
        mean = est['mean_k']
        target = self.target_at(mean)
        if self._fits_target(est, target):
            return target, True
        centre = 0.5 * sum(self._reach(est))
        point, program = mean, target
        for _ in range(_WORKING_POINT_STEPS):
            low, high = self.window(program)
            point = self.config.clip(centre - (0.5 * (low + high) - point))
            program = self.target_at(point)
            if self._fits_target(est, program):
                return program, True
        return target, False

    def _alias_mass(self, post: Tuple[np.ndarray, np.ndarray], mean: float,
                    w_target: float) -> float:
        # The probability farther than W_target from the mean: beyond the target's
        # neighbouring half fringes (where its aliases lie).
        x, mass = post
        return float(mass[np.abs(x - mean) > w_target].sum())

    def _climb(self, est: Dict[str, float], now: float,
               post: Optional[Tuple[np.ndarray, np.ndarray]]) -> Optional[PulseProgram]:
        cfg = self.config
        credible = est['credible_high_k'] - est['credible_low_k']
        unimodal = self._unimodal(est)
        if not self._rate_ok(now):
            self.reason = f'localising: stage {self.stage}, rate-limited'
            return None
        if unimodal:
            target, fits = self.working_point(est)
            w_target = self.width(target)
            low, high = self.window(target)
            alias = 0.0 if post is None else self._alias_mass(
                post, 0.5 * (low + high), w_target)
            if fits and alias <= cfg.handover_alias_probability:
                self.state, self.stage = 'tracking', None
                self.handovers += 1
                self.tracked, self.checking, self._check_end_s = target, False, now
                return self._publish(
                    target, now, f'fringe localised: credible width {credible:.4g} K < '
                    f'{cfg.handover_fraction} x target window {w_target:.4g} K'
                    + ('' if post is None else f', {alias:.2g} beyond one window')
                    + f'; tracking at {target.operating_temperature_k:.4f} K')
        if self._designing(post):
            prog, text = self._design(est, post)
            if self._same_program(prog):
                self.reason = f'localising: keeping the running program ({text})'
                return None
            return self._publish(prog, now, f'localising: {text}')
        found = None
        if unimodal or (self.stage == 0 and est['main_mode_probability']
                        >= cfg.first_stage_advance_probability):
            found = self._fitting_stage(est, self.stage)
        if found is None and not unimodal:
            found = self._fitting_stage(est, self.stage, modes=True)
        if found is not None:
            k, prog = found
            self.stage = k
            return self._publish(
                prog, now, f'localising: credible width {credible:.4g} K'
                + ('' if unimodal else f' and all {int(est["modes"])} modes')
                + f' fit stage {k} (Ramsey tau {self.taus[k]:.3g} s, window '
                f'{self.width(prog):.4g} K) at {prog.operating_temperature_k:.4f} K')
        if not unimodal and self.stage > 0 and not self._holds_modes(est, self.program):
            self.stage -= 1
            prog = self.stage_at(self.stage, est['mean_k'])
            return self._publish(
                prog, now, f'localising: {int(est["modes"])} modes, main mode '
                f'{est["main_mode_probability"]:.4f} < {cfg.unimodal_probability}: down to '
                f'stage {self.stage} (Ramsey tau {self.taus[self.stage]:.3g} s, window '
                f'{self.width(prog):.4g} K) at {prog.operating_temperature_k:.4f} K')
        low, high = self.window(self.program)
        offset = est['mean_k'] - self.program.operating_temperature_k
        outside = not low < est['credible_low_k'] < est['credible_high_k'] < high
        if abs(offset) > cfg.retune_fraction * (high - low) or outside:
            prog = self.stage_at(self.stage, est['mean_k'])
            if prog.content_hash() != self.program.content_hash():
                return self._publish(
                    prog, now, f'localising: stage {self.stage} recentred at '
                    f'{prog.operating_temperature_k:.4f} K (offset {offset:+.4g} K'
                    + (', the credible interval beyond its window' if outside else '') + ')')
        self.reason = (f'localising: stage {self.stage}, credible width {credible:.4g} K, '
                       f'{int(est["modes"])} mode(s)')
        return None
