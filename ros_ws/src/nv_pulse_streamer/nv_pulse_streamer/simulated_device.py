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
A simulated device and counter: the backend without hardware.

:class:`SimulatedPulseStreamer` keeps what was streamed and "plays" it on a clock (immediately, or
in real time scaled by ``time_scale``). :class:`SimulatedCounter` is wired to it as a time
tagger is to the device's gate and sync outputs: it reads the streamed sequence back
(:func:`~nv_pulse_streamer.played.decode`, :func:`~nv_pulse_streamer.played.played_program`:
the pulses' phases, angles and times as the device would output them) and returns the photon
counts that nv_core's simulated sensor gives for that sequence at the true temperature. The
counts are thus as right as the compiler: a wrong phase, angle or spacing in the sequence
gives wrong physics downstream. Used by the tests and by the node's ``transport:=simulated``
(a dry run of a configuration).
"""

import math
import time
from typing import Callable, Optional, Tuple

import numpy as np
from nv_core.simulation import BackendLimits, Batch, SimulatedSensor

from .config import HardwareConfig
from .device import Counter, DeviceInfo, Transport
from .errors import CompileError, DeviceError
from .played import decode, played_program


#: The outputs of the safe state, as :meth:`SimulatedPulseStreamer.outputs` reads them back:
#: (digital channels high as a bit mask, A0 [V], A1 [V]).
SAFE_OUTPUTS = (0, 0.0, 0.0)
#: What the simulated device says of itself (:meth:`SimulatedPulseStreamer.connect`).
SIMULATED_INFO = DeviceInfo(serial='SIM-0001', firmware='simulated', hardware='simulated 8/2',
                            digital_channels=8, analog_channels=2, analog_range_v=1.0)


class SimulatedPulseStreamer(Transport):
    """
    Simulated Pulse Streamer: records the calls, finishes after the streamed time, reads back.

    ``time_scale`` s: a batch of N runs of a T ns sequence finishes N T 1e-9 / s wall seconds
    after ``start_now`` (0: at once). ``fail`` set to ``'connect'``, ``'stream'``,
    ``'start_now'``, ``'has_finished'`` or ``'safe_state'`` makes that call raise
    :class:`~nv_pulse_streamer.errors.DeviceError` (a device that went away), ``'*'`` every
    call (a lost connection), until cleared. :meth:`outputs` reads the outputs back as the
    device holds them: ``None`` while a started sequence plays, else the constant levels
    (``initial_outputs`` until the first :meth:`safe_state` or finished run; a finished run
    leaves the streamed final state, all 0). ``info`` is what :meth:`connect` returns (a test
    gives another device). Each :meth:`safe_state` is timed on ``clock`` (``safe_at``).
    """

    def __init__(self, *, time_scale: float = 0.0,
                 clock: Callable[[], float] = time.monotonic,
                 initial_outputs: Tuple[int, float, float] = SAFE_OUTPUTS,
                 info: DeviceInfo = SIMULATED_INFO) -> None:
        self.time_scale = float(time_scale)
        self._clock = clock
        self.info = info
        self.sequence = None
        self.n_runs = 0
        self.streams = 0
        self.started_at: Optional[float] = None
        self.fail = ''
        self.closed = False
        self.connected = False
        self.levels = tuple(initial_outputs)
        self.safe_states = 0
        self.safe_at: Optional[float] = None

    def _maybe_fail(self, what: str) -> None:
        if self.fail in (what, '*'):
            raise DeviceError(f'simulated Pulse Streamer: {what} failed (device unreachable)')

    def connect(self) -> DeviceInfo:
        """Connect (again after a close) and return :attr:`info`."""
        self._maybe_fail('connect')
        self.connected, self.closed = True, False
        return self.info

    def stream(self, sequence, n_runs: int) -> None:
        """Keep ``sequence`` and ``n_runs``."""
        self._maybe_fail('stream')
        self.sequence, self.n_runs = sequence, int(n_runs)
        self.streams += 1
        self.started_at = None

    def start_now(self) -> None:
        """Start the kept sequence on the clock."""
        self._maybe_fail('start_now')
        if self.sequence is None:
            raise DeviceError('simulated Pulse Streamer: start_now before stream')
        self.started_at = self._clock()

    def _played_out(self) -> bool:
        if self.time_scale == 0.0:
            return True
        seconds = self.n_runs * self.sequence.getDuration() * 1e-9 / self.time_scale
        return self._clock() - self.started_at >= seconds

    def has_finished(self) -> bool:
        """Return whether the streamed time has passed since ``start_now``."""
        self._maybe_fail('has_finished')
        return self.started_at is not None and self._played_out()

    def outputs(self) -> Optional[Tuple[int, float, float]]:
        """Read the outputs back: ``None`` while a sequence plays, else (mask, A0, A1)."""
        if self.started_at is not None:
            if not self._played_out():
                return None
            self.started_at, self.levels = None, SAFE_OUTPUTS    # the final state: all 0
        return self.levels

    def safe_state(self) -> None:
        """Stop what plays and hold every output low / at 0 V (``forceFinal`` + constant)."""
        self._maybe_fail('safe_state')
        self.started_at = None
        self.levels = SAFE_OUTPUTS
        self.safe_states += 1
        self.safe_at = self._clock()

    def close(self) -> None:
        """Set the safe state, then disconnect."""
        try:
            self.safe_state()
        finally:
            self.connected, self.closed = False, True


class SimulatedCounter(Counter):
    """
    Simulated counter: the counts of a simulated NV sample for what the simulated device plays.

    ``sensor`` is a :class:`nv_core.simulation.SimulatedSensor` (its trajectory is the true
    temperature, its lab time advances with the shots); its limits must admit every program
    (:func:`make_sample` builds one).
    """

    def __init__(self, transport: SimulatedPulseStreamer, sensor: SimulatedSensor,
                 config: HardwareConfig) -> None:
        self.transport = transport
        self.sensor = sensor
        self.config = config
        self._shots = 0
        self._key = None
        self.last_batch: Optional[Batch] = None

    def start(self, shots: int) -> None:
        """Arm the sample with the sequence the simulated device holds."""
        sequence = self.transport.sequence
        if sequence is None:
            raise DeviceError('simulated counter: nothing streamed')
        if self._key is not sequence:
            try:
                program = played_program(decode(sequence, self.config), self.config)
            except CompileError as error:
                raise DeviceError(f'simulated counter: the sample cannot be simulated for '
                                  f'this sequence: {error}') from None
            self.sensor.arm(program)
            self._key = sequence
        self._shots = int(shots)

    def counts(self) -> np.ndarray:
        """Return per-shot counts for the started shots (from the sample's histogram)."""
        if not self._shots:
            raise DeviceError('simulated counter: not started')
        batch = self.sensor.run(self._shots)
        self.last_batch = batch
        self._shots = 0
        return np.repeat(np.arange(batch.histogram.size), batch.histogram)


def make_sample(trajectory, rng: np.random.Generator, **options) -> SimulatedSensor:
    """Return a simulated sample for :class:`SimulatedCounter` (no limits of its own)."""
    limits = BackendLimits(max_programs_per_s=math.inf)
    return SimulatedSensor(trajectory, rng, limits=limits, **options)
