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

"""Typed errors of nv_pulse_streamer, all under :class:`PulseStreamerError`."""

from nv_core.errors import FieldError, NVCoreError, ProgramError


class PulseStreamerError(NVCoreError):
    """Root of the errors of nv_pulse_streamer."""


class CompileError(PulseStreamerError, ProgramError):
    """
    A program cannot be played on the device as configured.

    :attr:`field` names the program field (``'tau_s'``, ``'t_read_s'``, ``'euler_rad'``, ...)
    or, for a check of a compiled sequence, the channel (``'laser'``, ``'mw_switch'``, ``'i'``,
    ``'q'``, ``'counter_gate'``, ``'sync'``) or ``'sequence'``. A ``ProgramError``, so the
    driver answers it on ``program_status`` like any rejected program.
    """


class ConfigError(PulseStreamerError, FieldError):
    """A hardware configuration value is malformed; :attr:`field` is its name."""


class DeviceError(PulseStreamerError, RuntimeError):
    """The device, its transport or the counter failed (not a property of the program)."""
