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
Typed exceptions of nv_core, all under one root :class:`NVCoreError`.

Every exception the library raises on purpose is defined here, so that a caller (a node, the
replay tool, a script) can catch the suite's own errors with ``except NVCoreError`` and let a
bug (a plain ``ValueError`` or ``TypeError`` from numpy, say) propagate as what it is. Errors
about a named field carry that field as an attribute (``error.field``), so a node reports it
without parsing the message text.
"""

from typing import Optional


class NVCoreError(Exception):
    """Root of every error raised by nv_core."""


class FieldError(NVCoreError, ValueError):
    """
    A value of a named field is malformed or out of range.

    ``str(error)`` is ``'<field>: <reason>'``; the parts are the attributes :attr:`field`
    and :attr:`reason`.
    """

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f'{field}: {reason}')
        self.field = str(field)
        self.reason = str(reason)

    def __reduce__(self):
        return (type(self), (self.field, self.reason))


class ParameterError(FieldError):
    """An :class:`~nv_core.parameters.NVParameters` field is out of its physical range."""


class ProgramError(FieldError):
    """
    A pulse program is malformed.

    :attr:`field` is the offending field of the program's plain-dict form (``'protocol'``,
    ``'tau_s'``, ``'euler_rad'``, ...) or ``'program'`` for the program as a whole.
    """


class OptionError(NVCoreError, ValueError):
    """An option of a solver, optimiser or command has a value out of its allowed range."""


class UnknownOptionError(OptionError, TypeError):
    """An unknown or ill-typed keyword option was passed (a ``TypeError``, as Python's own)."""


class TableError(NVCoreError, ValueError):
    """A table of optimal angles is malformed or does not match the requested entry."""


class HistogramError(FieldError):
    """A photon-count histogram is malformed (its field is ``'histogram'``)."""

    def __init__(self, reason: str, field: Optional[str] = None) -> None:
        super().__init__(field or 'histogram', reason)

    def __reduce__(self):
        return (type(self), (self.reason, self.field))


class ReadoutError(FieldError):
    """An input of the readout model (z, shots, model name, generator) is out of range."""


class AnalysisError(NVCoreError, ValueError):
    """An analysis (fringe fit, bandwidth, closed form) cannot be carried out for its input."""


class LimitError(ProgramError):
    """
    A program or a run request exceeds a resource limit of a backend.

    :attr:`field` is the program field or request argument over the limit (``'depth'``,
    ``'shots'``) or ``'program'`` for the rate of programs
    (:class:`~nv_core.simulation.BackendLimits`).
    """


class InterlockError(ProgramError):
    """
    A program exceeds a safety ceiling of a backend's interlock.

    :attr:`field` is ``'optical_duty'`` (laser-on time (t_init + t_read) over the cycle) or
    ``'microwave_duty'`` (pulse time over the cycle); see :mod:`nv_core.simulation`.
    """


class SimulationError(FieldError):
    """A setting of the simulated sensor (trajectory, imperfection, lab time) is out of range."""


class NotArmedError(NVCoreError, RuntimeError):
    """A backend was asked to run shots before a program was armed."""
