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
The hardware configuration of a Pulse Streamer 8/2 set-up (frozen, validated).

One flat set of named values, the same names as the ``pulse_streamer`` node's ROS parameters,
so that ``config/pulse_streamer.yaml`` (a ROS 2 parameter file) configures both the node and
the ROS-free compiler (:func:`load_config`). Units are SI and in the names; times that become
edges must be whole nanoseconds (the device's resolution).

Channels: four digital outputs (``laser_channel`` the AOM driver's TTL, ``mw_switch_channel``
the microwave switch, ``counter_gate_channel`` the gate of the photon counter, ``sync_channel``
a marker at the start of every shot) and the two analog outputs as the I and Q inputs of the
microwave source's IQ modulator (``i_channel``, ``q_channel``).

Delays: ``<channel>_delay_s`` is how long after its programmed edge the channel's effect
reaches the sample (AOM: the acoustic transit, ~100-800 ns; switch: ~10-50 ns). The compiler
moves every edge earlier by its channel's delay, behind a lead pad of the largest delay, so
that light, microwaves and gate meet at the sample as the program says.

Microwave pulses: at the I/Q amplitude ``rabi_amplitude_v`` the Rabi frequency is
``rabi_frequency_hz`` (a rotation of beta takes beta / (2 pi f_Rabi)); the Rabi frequency
scales linearly with the amplitude. ``pulse_mode`` ``'amplitude'`` plays every x-rotation in
the program's ``t_p_s`` with the amplitude scaled to beta; ``'duration'`` plays it at
``rabi_amplitude_v`` for beta / (2 pi f_Rabi), lengthened to an even number of nanoseconds
with the amplitude scaled down to keep the angle. The source's carrier is fixed at
``mw_source_frequency_hz``; a program's drive frequency (its rotating frame) is realised by
advancing the pulse phases (see :mod:`~nv_pulse_streamer.compiler`), up to
``max_detuning_hz`` away from the carrier.
"""

from dataclasses import dataclass, fields
import math
import numbers
from pathlib import Path
from typing import Any, Dict, Mapping, Union

from nv_core.programs import resonant_frequency_hz

from .errors import ConfigError

#: Values of :attr:`HardwareConfig.pulse_mode`.
PULSE_MODES = ('amplitude', 'duration')
#: Digital and analog outputs of a Pulse Streamer 8/2.
DIGITAL_CHANNELS = 8
ANALOG_CHANNELS = 2
#: Analog output range of the device [V].
ANALOG_RANGE_V = 1.0
#: The digital roles and the analog roles, by the name the errors and edges use.
DIGITAL_ROLES = ('laser', 'mw_switch', 'counter_gate', 'sync')
ANALOG_ROLES = ('i', 'q')
#: Largest channel delay or guard accepted [s].
MAX_DELAY_S = 1e-3


@dataclass(frozen=True)
class HardwareConfig:
    """
    Channel map, delays, microwave calibration and device limits of one set-up.

    Attributes
    ----------
    address
        IP address or host name of the Pulse Streamer (only the device transport uses it).
    laser_channel, mw_switch_channel, counter_gate_channel, sync_channel
        Digital outputs 0..7, distinct.
    i_channel, q_channel
        Analog outputs 0, 1 (distinct): the I and Q inputs of the source's IQ modulator.
    laser_delay_s, mw_switch_delay_s, counter_gate_delay_s, sync_delay_s, iq_delay_s
        Delay from a programmed edge to its effect at the sample [s], whole ns, >= 0.
    pulse_mode
        ``'amplitude'`` (x-rotations in t_p with the amplitude scaled) or ``'duration'``.
    rabi_frequency_hz
        Rabi frequency at the I/Q amplitude ``rabi_amplitude_v`` [Hz].
    rabi_amplitude_v
        The calibration amplitude sqrt(I^2 + Q^2) [V], the amplitude of ``'duration'`` pulses.
    amplitude_limit_v
        Largest |I| and |Q| the compiler may program [V] (<= the device's 1 V).
    iq_phase_sign
        +1 or -1: the sign that maps the drive phase phi to I = A cos(s phi), Q = A sin(s phi)
        (depends on the modulator and the sideband; calibrate it, see the lab guide).
    iq_settle_s
        Time the I/Q values are set before the switch opens [s] (modulator settling).
    iq_hold_s
        Time they are held after the switch has closed [s].
    mw_source_frequency_hz
        Carrier (LO) frequency of the microwave source [Hz]; the default is resonant at
        305 K for the paper's sensor.
    max_detuning_hz
        Largest |f_mw - f_source| of a program realised by phase advance [Hz]. The pulses are
        played at the carrier, so they are detuned by up to this from a resonant drive: keep
        it well below ``rabi_frequency_hz`` (default 2 MHz, 0.2 f_Rabi: a pi pulse then
        inverts ~96 %; neither the model nor the simulated device includes this error).
    laser_mw_guard_s
        Least time between the laser and the microwaves at the sample [s] (the AOM's fall
        time; 0 allows back to back): the program's ``t_dead_s`` must cover it before the
        first pulse, and the readout starts this long after the last one.
    gate_start_s, gate_length_s
        The counter gate inside the readout laser window: start after the laser's rising
        edge, and length (0: to the end of the window) [s].
    sync_pulse_s
        Length of the marker at the start of every shot [s].
    min_digital_pulse_s
        Shortest high or low level of a digital output the device plays [s] (2 ns).
    min_analog_segment_s
        Shortest analog level [s] (the 8/2's analog outputs update at 125 MSa/s: 8 ns).
    max_sequence_steps
        Most steps (``getData()`` rows) of one streamed sequence (2e6 on the 8/2).

    """

    address: str = ''
    laser_channel: int = 0
    mw_switch_channel: int = 1
    counter_gate_channel: int = 2
    sync_channel: int = 3
    i_channel: int = 0
    q_channel: int = 1
    laser_delay_s: float = 0.0
    mw_switch_delay_s: float = 0.0
    counter_gate_delay_s: float = 0.0
    sync_delay_s: float = 0.0
    iq_delay_s: float = 0.0
    pulse_mode: str = 'amplitude'
    rabi_frequency_hz: float = 10e6
    rabi_amplitude_v: float = 0.5
    amplitude_limit_v: float = 0.5
    iq_phase_sign: int = 1
    iq_settle_s: float = 20e-9
    iq_hold_s: float = 10e-9
    mw_source_frequency_hz: float = round(resonant_frequency_hz(305.0))
    max_detuning_hz: float = 2e6
    laser_mw_guard_s: float = 0.0
    gate_start_s: float = 0.0
    gate_length_s: float = 0.0
    sync_pulse_s: float = 10e-9
    min_digital_pulse_s: float = 2e-9
    min_analog_segment_s: float = 8e-9
    max_sequence_steps: int = 2_000_000

    def __post_init__(self) -> None:
        if not isinstance(self.address, str):
            raise ConfigError('address', f'expected a string, got {self.address!r}')
        for role in DIGITAL_ROLES:
            _set(self, f'{role}_channel', _integer(f'{role}_channel', self.channel(role),
                                                   0, DIGITAL_CHANNELS - 1))
        for role in ANALOG_ROLES:
            _set(self, f'{role}_channel', _integer(f'{role}_channel', self.channel(role),
                                                   0, ANALOG_CHANNELS - 1))
        for roles in (DIGITAL_ROLES, ANALOG_ROLES):
            seen: Dict[int, str] = {}
            for role in roles:
                channel = self.channel(role)
                if channel in seen:
                    raise ConfigError(f'{role}_channel', f'expected a channel of its own, got '
                                      f'{channel}, already {seen[channel]}_channel')
                seen[channel] = role
        for name in ('laser_delay_s', 'mw_switch_delay_s', 'counter_gate_delay_s',
                     'sync_delay_s', 'iq_delay_s', 'iq_settle_s', 'iq_hold_s',
                     'laser_mw_guard_s', 'gate_start_s', 'gate_length_s'):
            _set(self, name, _whole_ns(name, getattr(self, name), positive=False))
        for name in ('sync_pulse_s', 'min_digital_pulse_s', 'min_analog_segment_s'):
            _set(self, name, _whole_ns(name, getattr(self, name), positive=True))
        if self.pulse_mode not in PULSE_MODES:
            raise ConfigError('pulse_mode', f'expected one of {list(PULSE_MODES)}, '
                              f'got {self.pulse_mode!r}')
        for name in ('rabi_frequency_hz', 'rabi_amplitude_v', 'amplitude_limit_v',
                     'mw_source_frequency_hz', 'max_detuning_hz'):
            _set(self, name, _positive(name, getattr(self, name)))
        if self.amplitude_limit_v > ANALOG_RANGE_V:
            raise ConfigError('amplitude_limit_v', f'expected at most the device range '
                              f'{ANALOG_RANGE_V} V, got {self.amplitude_limit_v!r}')
        if self.rabi_amplitude_v > self.amplitude_limit_v:
            raise ConfigError('rabi_amplitude_v', f'expected at most amplitude_limit_v '
                              f'{self.amplitude_limit_v} V, got {self.rabi_amplitude_v!r}')
        sign = self.iq_phase_sign
        if isinstance(sign, bool) or sign not in (1, -1):
            raise ConfigError('iq_phase_sign', f'expected +1 or -1, got {sign!r}')
        _set(self, 'iq_phase_sign', int(sign))
        if self.sync_pulse_s < self.min_digital_pulse_s:
            raise ConfigError('sync_pulse_s', f'expected at least min_digital_pulse_s '
                              f'{self.min_digital_pulse_s:g} s, got {self.sync_pulse_s:g}')
        if self.gate_length_s and self.gate_length_s < self.min_digital_pulse_s:
            raise ConfigError('gate_length_s', f'expected 0 or at least min_digital_pulse_s '
                              f'{self.min_digital_pulse_s:g} s, got {self.gate_length_s:g}')
        _set(self, 'max_sequence_steps', _integer('max_sequence_steps', self.max_sequence_steps,
                                                  1, 2_000_000))

    # -------------------------------------------------------------- derived
    def channel(self, role: str) -> int:
        """Return the output of ``role`` (a digital or an analog role: the device's channel)."""
        return getattr(self, f'{role}_channel')

    def delay_ns(self, role: str) -> int:
        """Return the delay of ``role`` in whole ns (``'i'`` and ``'q'``: ``iq_delay_s``)."""
        name = 'iq_delay_s' if role in ANALOG_ROLES else f'{role}_delay_s'
        return ns(getattr(self, name))

    def to_dict(self) -> Dict[str, Any]:
        """Return the plain dict form (the parameter names and values)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], *,
                  allow_extra: bool = False) -> 'HardwareConfig':
        """
        Build from a mapping of parameter names; missing names take the defaults.

        An unknown name raises :class:`ConfigError` (field: the name) unless ``allow_extra``
        (a node's parameter file also holds the node's other parameters).
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown and not allow_extra:
            raise ConfigError(unknown[0], f'unknown hardware configuration value (known: '
                              f'{", ".join(sorted(known))})')
        return cls(**{k: v for k, v in values.items() if k in known})


def ns(seconds: float) -> int:
    """Return ``seconds`` as a whole number of nanoseconds (rounded)."""
    return int(round(seconds * 1e9))


def load_parameters(path: Union[str, Path]) -> Dict[str, Any]:
    """
    Return the ``ros__parameters`` of a ROS 2 parameter file (its only node entry).

    The file maps one node name (or ``/**``) to ``{'ros__parameters': {...}}``; a file that
    does not, or several entries, raise :class:`ConfigError` (field ``'file'``).
    """
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError) as error:
        raise ConfigError('file', f'cannot read {path}: {error}') from None
    if not isinstance(data, dict) or len(data) != 1:
        raise ConfigError('file', f'{path}: expected one node entry (e.g. "/**:") holding '
                          f'ros__parameters')
    entry = next(iter(data.values()))
    if not isinstance(entry, dict) or not isinstance(entry.get('ros__parameters'), dict):
        raise ConfigError('file', f'{path}: expected "ros__parameters:" under the node entry')
    return dict(entry['ros__parameters'])


def load_config(path: Union[str, Path]) -> HardwareConfig:
    """Return the :class:`HardwareConfig` of a parameter file (other parameters ignored)."""
    return HardwareConfig.from_dict(load_parameters(path), allow_extra=True)


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


def _integer(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) \
            or not low <= value <= high:
        raise ConfigError(name, f'expected an integer in [{low}, {high}], got {value!r}')
    return int(value)


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not math.isfinite(value) or not value > 0.0:
        raise ConfigError(name, f'expected a finite number > 0, got {value!r}')
    return float(value)


def _whole_ns(name: str, value: Any, *, positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not math.isfinite(value) or value < 0.0 or value > MAX_DELAY_S \
            or (positive and value == 0.0):
        bound = '> 0' if positive else '>= 0'
        raise ConfigError(name, f'expected a time {bound} and <= {MAX_DELAY_S:g} s, '
                          f'got {value!r}')
    if abs(value * 1e9 - round(value * 1e9)) > 1e-6:
        raise ConfigError(name, f'expected whole nanoseconds (the device resolution), got '
                          f'{value!r} s')
    return float(value)
