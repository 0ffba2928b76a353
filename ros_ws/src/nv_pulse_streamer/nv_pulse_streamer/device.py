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
The device side: a thin transport, the counter interface, and the backend over both.

:class:`PulseStreamerBackend` implements :class:`nv_core.simulation.Backend` (the interface of
the simulated sensor) for a Pulse Streamer: :meth:`~PulseStreamerBackend.arm` applies the
backend limits and the interlock unchanged (:func:`nv_core.simulation.apply_limits`), the
rate of programs, then compiles (:func:`~nv_pulse_streamer.compiler.compile_program`); a batch
of N shots streams the compiled shot with ``n_runs=N`` and reads N per-shot counts from the
counter. The node drives a batch in steps (:meth:`~PulseStreamerBackend.start`,
:meth:`~PulseStreamerBackend.finished`, :meth:`~PulseStreamerBackend.collect`) so that its
executor stays free while the device plays; :meth:`~PulseStreamerBackend.run` does all three.

The device is behind :class:`Transport` (:class:`PulseStreamerTransport`: ``PulseStreamer(ip)``,
``getSerial``, ``getFirmwareVersion``, ``getHardwareVersion``, ``stream``, ``startNow``,
``hasFinished``, and for the safe state ``forceFinal`` + ``constant(OutputState.ZERO())``,
nothing else) and the photon counter behind
:class:`Counter` (a time tagger or a DAQ counting clicks while the gate is high, one value per
gate; the vendors' time-tagger software is not on PyPI, so a lab writes the few lines of its
own, see the lab guide). :mod:`~nv_pulse_streamer.simulated_device` simulates both (no
device needed).
"""

import abc
from dataclasses import asdict, dataclass
import math
import time
from typing import Callable, Dict, Optional

import numpy as np
from nv_core.errors import InterlockError, NotArmedError
from nv_core.programs import PulseProgram
from nv_core.simulation import (apply_limits, ArmReport, Backend, BackendLimits, Batch,
                                microwave_duty, optical_duty)
from nv_core.simulation.backend import batch_shots, ProgramRateLimiter

from .compiler import compile_program, CompiledProgram
from .config import HardwareConfig
from .errors import DeviceError

#: Poll period of :meth:`PulseStreamerBackend.run` [s].
POLL_S = 0.001


@dataclass(frozen=True)
class DeviceInfo:
    """What :meth:`Transport.connect` reads of the device: its identity and channel limits."""

    serial: str
    firmware: str
    hardware: str
    #: Digital outputs (channels 0 .. n - 1).
    digital_channels: int
    #: Analog outputs (channels 0 .. n - 1).
    analog_channels: int
    #: Largest |voltage| of an analog output [V].
    analog_range_v: float

    def as_dict(self) -> Dict[str, str]:
        """Return the fields as text (the key-values of ``/diagnostics``)."""
        return {name: f'{value:g}' if isinstance(value, float) else str(value)
                for name, value in asdict(self).items()}


def check_device(config: HardwareConfig, info: DeviceInfo) -> None:
    """
    Check the configuration against the device read by :meth:`Transport.connect`.

    Raises :class:`~nv_pulse_streamer.errors.DeviceError` (``failed check: ...``) for a
    channel the device does not have or an amplitude beyond its analog range.
    """
    problems = []
    for name in ('laser_channel', 'mw_switch_channel', 'counter_gate_channel', 'sync_channel'):
        channel = getattr(config, name)
        if not 0 <= channel < info.digital_channels:
            problems.append(f'{name} {channel} is not one of its {info.digital_channels} '
                            f'digital outputs')
    for name in ('i_channel', 'q_channel'):
        channel = getattr(config, name)
        if not 0 <= channel < info.analog_channels:
            problems.append(f'{name} {channel} is not one of its {info.analog_channels} '
                            f'analog outputs')
    if config.amplitude_limit_v > info.analog_range_v:
        problems.append(f'amplitude_limit_v {config.amplitude_limit_v:g} V exceeds its analog '
                        f'range {info.analog_range_v:g} V')
    if problems:
        raise DeviceError(f'failed check of the device {info.serial} ({info.hardware}): '
                          + '; '.join(problems))


class Transport(abc.ABC):
    """
    The device: connect, upload one sequence, start it, tell when it has finished.

    :meth:`safe_state` sets every output to its safe level: digital outputs (laser, microwave
    switch, counter gate, sync) low and the analog ones (I, Q) at 0 V, stopping what plays.
    """

    @abc.abstractmethod
    def connect(self) -> DeviceInfo:
        """Connect to the device (if not connected) and return what it says of itself."""

    @abc.abstractmethod
    def safe_state(self) -> None:
        """Stop what plays and hold every output at its safe level (low, 0 V)."""

    @abc.abstractmethod
    def stream(self, sequence, n_runs: int) -> None:
        """Upload ``sequence`` to run ``n_runs`` times on the next start, outputs 0 after."""

    @abc.abstractmethod
    def start_now(self) -> None:
        """Start the uploaded sequence (software trigger)."""

    @abc.abstractmethod
    def has_finished(self) -> bool:
        """Return whether the started sequence has run ``n_runs`` times."""

    def close(self) -> None:
        """Set the safe state (laser and microwaves off), then release the device."""
        self.safe_state()


class Counter(abc.ABC):
    """A photon counter: one value per counter-gate window of the streamed shots."""

    @abc.abstractmethod
    def start(self, shots: int) -> None:
        """Prepare to count ``shots`` gate windows (called after ``stream``, before start)."""

    @abc.abstractmethod
    def counts(self) -> np.ndarray:
        """Return the photon counts of the ``shots`` windows (integers >= 0), in order."""

    def close(self) -> None:
        """Release the counter."""


class PulseStreamerTransport(Transport):
    """
    The real device through the vendor's client (``pulsestreamer.PulseStreamer(address)``).

    Connects on :meth:`connect` (or the first use); arms a software trigger so that ``stream``
    uploads and ``start_now`` starts. Every error of the client becomes a
    :class:`~nv_pulse_streamer.errors.DeviceError` naming the call. The channel limits are the
    client's own for the Pulse Streamer 8/2 (``OutputState.digital_channel``,
    ``analog_channel``, ``analog_range``): the device does not report them.
    """

    def __init__(self, address: str) -> None:
        if not address:
            raise DeviceError('no device address (parameter address) for the Pulse Streamer')
        self.address = address
        self._device = None

    def _call(self, what: str, fn: Callable[[], object]) -> object:
        try:
            return fn()
        except DeviceError:
            raise
        except Exception as error:      # noqa: B902 (the client raises anything: wrap it)
            raise DeviceError(f'Pulse Streamer at {self.address}: {what} failed: '
                              f'{error}') from error

    def _ps(self):
        if self._device is None:
            def connect():
                import pulsestreamer
                device = pulsestreamer.PulseStreamer(self.address)
                device.setTrigger(start=pulsestreamer.TriggerStart.SOFTWARE,
                                  rearm=pulsestreamer.TriggerRearm.AUTO)
                return device
            self._device = self._call('connect', connect)
        return self._device

    def connect(self) -> DeviceInfo:
        """Connect and read the serial, the firmware and hardware versions."""
        from pulsestreamer import OutputState
        device = self._ps()
        return DeviceInfo(
            serial=str(self._call('getSerial', device.getSerial)),
            firmware=str(self._call('getFirmwareVersion', device.getFirmwareVersion)),
            hardware=str(self._call('getHardwareVersion', device.getHardwareVersion)),
            digital_channels=int(OutputState.digital_channel),
            analog_channels=int(OutputState.analog_channel),
            analog_range_v=float(OutputState.analog_range))

    def safe_state(self) -> None:
        """``forceFinal`` (the streamed final state: all 0), then ``constant`` all 0."""
        if self._device is None:
            return                      # not connected: nothing of ours plays
        from pulsestreamer import OutputState
        device = self._device
        self._call('forceFinal', device.forceFinal)
        self._call('constant', lambda: device.constant(OutputState.ZERO()))

    def stream(self, sequence, n_runs: int) -> None:
        """Upload ``sequence`` with ``n_runs`` repetitions; final state all outputs 0."""
        from pulsestreamer import OutputState
        device = self._ps()
        self._call('stream', lambda: device.stream(sequence, n_runs=int(n_runs),
                                                   final=OutputState.ZERO()))

    def start_now(self) -> None:
        """Start the uploaded sequence."""
        device = self._ps()
        self._call('startNow', device.startNow)

    def has_finished(self) -> bool:
        """Return whether the streamed runs are done."""
        device = self._ps()
        return bool(self._call('hasFinished', device.hasFinished))

    def close(self) -> None:
        """Set the safe state (all outputs 0) and drop the connection (even if that failed)."""
        try:
            self.safe_state()
        finally:
            self._device = None


class PulseStreamerBackend(Backend):
    """
    :class:`nv_core.simulation.Backend` on a Pulse Streamer (see the module docstring).

    ``clock`` is the wall clock of the rate of programs. Lab time advances by N t_cyc per
    batch of N shots, t_cyc the played program's cycle (the device's period); with
    ``lab_clock`` (seconds, e.g. :func:`time.monotonic`) a batch starts at the later of the
    previous batch's end and the clock's time of its start (from the first batch on), so the
    time between batches (upload, start, counter read-out) counts as lab time too, as it
    does for a real sample that drifts meanwhile.

    The interlock is applied to the program as requested (:func:`nv_core.simulation.apply_limits`)
    and again to what the device plays: the duties of the compiled shot (laser windows and the
    microwave pulses as played, over the period), so that ``'duration'`` pulses longer than t_p
    or a rounded tau cannot pass a ceiling unnoticed.
    """

    def __init__(self, config: HardwareConfig, transport: Transport, counter: Counter, *,
                 limits: Optional[BackendLimits] = None, lab_time_s: float = 0.0,
                 clock: Callable[[], float] = time.monotonic,
                 lab_clock: Optional[Callable[[], float]] = None) -> None:
        self.config = config
        self._lab_clock = lab_clock
        self._lab_origin: Optional[float] = None
        self.transport = transport
        self.counter = counter
        self._limits = limits if limits is not None else BackendLimits()
        self._rate = ProgramRateLimiter(self._limits.max_programs_per_s, clock)
        self._lab_time_s = float(lab_time_s)
        self._armed: Optional[ArmReport] = None
        self._compiled: Optional[CompiledProgram] = None
        self._running = None        # (report, compiled, shots) of the batch on the device
        self._seq = 0

    @property
    def limits(self) -> BackendLimits:
        """Resource limits and interlock ceilings."""
        return self._limits

    @property
    def lab_time_s(self) -> float:
        """Lab time [s] where the next batch starts."""
        return self._lab_time_s

    @property
    def armed(self) -> Optional[ArmReport]:
        """Report of the program that the next batch plays (``None`` while idle)."""
        return self._armed

    @property
    def compiled(self) -> Optional[CompiledProgram]:
        """Return the compiled form of the armed program."""
        return self._compiled

    @property
    def batch_seq(self) -> int:
        """Index the next batch will carry."""
        return self._seq

    @property
    def running_report(self) -> Optional[ArmReport]:
        """Return the report of the program of the batch on the device (``None``: none)."""
        return None if self._running is None else self._running[0]

    @property
    def running(self) -> bool:
        """Whether a batch is on the device (started, not yet collected)."""
        return self._running is not None

    def arm(self, program: PulseProgram) -> ArmReport:
        """
        Check ``program`` (limits, interlock, rate), compile it, play it from the next batch.

        Raises the :class:`~nv_core.errors.ProgramError` family naming the field
        (``LimitError``, ``InterlockError``, :class:`~nv_pulse_streamer.errors.CompileError`);
        the armed program is then kept. A batch already on the device finishes with its own.
        """
        limited = apply_limits(program, self._limits)
        now = self._rate.check()
        compiled = self._compile(limited.program)
        played = compiled.program
        self._rate.record(now)
        self._compiled = compiled
        self._armed = ArmReport(
            program=played, requested=program,
            stretch_factor=played.cycle_time_s / program.cycle_time_s,
            optical_duty=optical_duty(played), microwave_duty=microwave_duty(played),
            cycle_time_s=played.cycle_time_s, content_hash=played.content_hash())
        return self._armed

    def _compile(self, program: PulseProgram) -> CompiledProgram:
        # Compile, then the interlock on the shot as played (stretching the idle time again if
        # that is the policy).
        compiled = compile_program(program, self.config)
        limits = self._limits
        period_s = compiled.period_ns * 1e-9
        laser_s = 1e-9 * sum(off - on for on, off in compiled.played.windows['laser'])
        pulses_s = 1e-9 * sum(p.off_ns - p.on_ns for p in compiled.pulses)
        needed = max(laser_s / limits.optical_duty_max, pulses_s / limits.microwave_duty_max)
        if needed <= period_s * (1.0 + 1e-12):
            return compiled
        if limits.on_duty_violation == 'reject':
            for name, busy, ceiling in (('optical_duty', laser_s, limits.optical_duty_max),
                                        ('microwave_duty', pulses_s,
                                         limits.microwave_duty_max)):
                if busy / period_s > ceiling:
                    raise InterlockError(
                        name, f'{busy / period_s:.6g} as played ({busy * 1e9:.6g} ns of '
                        f'{compiled.period_ns} ns) exceeds the ceiling {ceiling:.6g}; a '
                        f't_dose_s >= {needed:.6g} s meets it')
        return compile_program(program.replace(t_dose_s=math.ceil(needed * 1e9) * 1e-9),
                               self.config)

    def start(self, shots: Optional[int] = None) -> int:
        """Stream ``shots`` shots (default the program's) and start them; return ``shots``."""
        if self._armed is None:
            raise NotArmedError('no program armed: the backend is idle')
        if self._running is not None:
            raise DeviceError('a batch is already running: collect it first')
        report, compiled = self._armed, self._compiled
        shots = batch_shots(shots, report.program, self._limits)
        self.transport.stream(compiled.sequence, shots)
        self.counter.start(shots)
        self.transport.start_now()
        if self._lab_clock is not None:
            now = self._lab_clock()
            if self._lab_origin is None:
                self._lab_origin = now - self._lab_time_s
            self._lab_time_s = max(self._lab_time_s, now - self._lab_origin)
        self._running = (report, compiled, shots)
        return shots

    def finished(self) -> bool:
        """Return whether the running batch has finished on the device."""
        return self._running is not None and self.transport.has_finished()

    def collect(self) -> Batch:
        """Read the running batch's counts and return it (after :meth:`finished`)."""
        if self._running is None:
            raise DeviceError('no batch running')
        report, _, shots = self._running
        self._running = None
        counts = np.asarray(self.counter.counts())
        if counts.shape != (shots,) or counts.dtype.kind not in 'iu' \
                or (counts.size and counts.min() < 0):
            raise DeviceError(f'the counter returned {counts.shape} values of type '
                              f'{counts.dtype}, expected {shots} counts >= 0')
        histogram = np.bincount(counts.astype(np.int64)) if shots else np.zeros(1, np.int64)
        histogram = np.trim_zeros(histogram, 'b') if histogram.any() else histogram[:1]
        histogram.setflags(write=False)
        start = self._lab_time_s
        self._lab_time_s = start + shots * report.cycle_time_s
        batch = Batch(histogram=histogram, shots=shots, program_hash=report.content_hash,
                      batch_seq=self._seq, lab_start_s=start, lab_end_s=self._lab_time_s)
        self._seq += 1
        return batch

    def run(self, shots: Optional[int] = None, *, timeout_s: Optional[float] = None) -> Batch:
        """Run one batch to its end (blocking); :class:`DeviceError` after ``timeout_s``."""
        shots = self.start(shots)
        expected = shots * self._running[0].cycle_time_s
        timeout = 5.0 + 10.0 * expected if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        while not self.transport.has_finished():
            if time.monotonic() > deadline:
                self._running = None
                raise DeviceError(f'the batch of {shots} shots has not finished after '
                                  f'{timeout:.3g} s')
            time.sleep(POLL_S)
        return self.collect()

    def abandon(self) -> None:
        """Forget a running batch (after a device error); its counts are not read."""
        self._running = None

    def connect(self) -> DeviceInfo:
        """Connect to the device, read it and check the configuration against it."""
        info = self.transport.connect()
        check_device(self.config, info)
        return info

    def safe(self) -> None:
        """Put the outputs at the safe state now; a running batch is abandoned (not read)."""
        self._running = None
        self.transport.safe_state()

    def close(self) -> None:
        """Stop the device (the safe state), release it and the counter."""
        self._running = None
        try:
            self.transport.close()
        finally:
            self.counter.close()


def played_text(report: ArmReport, compiled: CompiledProgram) -> str:
    """Return the ``reason`` of an accepted program: what the device changed, if anything."""
    if not report.stretched:
        return ''
    changes = []
    for name in ('tau_s', 't_dose_s'):
        before, after = getattr(report.requested, name), getattr(report.program, name)
        if not math.isclose(before, after, rel_tol=0.0, abs_tol=1e-15):
            changes.append(f'{name} {before:.9g} -> {after:.9g} s')
    text = 'accepted; played with ' + ', '.join(changes)
    if compiled.lead_ns:
        text += f' (lead pad {compiled.lead_ns} ns)'
    if report.stretch_factor != 1.0:
        text += f', cycle x {report.stretch_factor:.6g}'
    return text
