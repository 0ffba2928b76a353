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
The one check of a real-number argument that the modules of :mod:`nv_core` share.

Each module raises its own error type (a program field raises
:class:`~nv_core.errors.ProgramError`, a simulation option
:class:`~nv_core.errors.SimulationError`, ...), so :func:`real_number` takes the error to raise
as a function ``error(field, reason)``; :func:`option_error` adapts
:class:`~nv_core.errors.OptionError`, whose message is ``'field: reason'``.
"""

import math
import numbers
from typing import Any, Callable

import numpy as np
from nv_core.errors import OptionError

#: Makes the exception of a failed check from the field's name and the reason.
ErrorFactory = Callable[[str, str], Exception]


def option_error(field: str, reason: str) -> OptionError:
    """Return an :class:`~nv_core.errors.OptionError` ``'field: reason'``."""
    return OptionError(f'{field}: {reason}')


def real_number(field: str, value: Any, error: ErrorFactory, *, finite: bool = True,
                positive: bool = False, nonnegative: bool = False) -> float:
    """
    Return ``value`` as a float, or raise ``error(field, reason)``.

    ``value`` must be a real number (a ``bool`` is not one), not NaN, finite unless
    ``finite`` is False, and > 0 with ``positive`` or >= 0 with ``nonnegative``. The reason
    names the rule and the value: ``'expected a real number, got 'a''``, ``'expected a finite
    number, got inf'``, ``'expected a value > 0, got -1.0'``.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise error(field, f'expected a real number, got {value!r}')
    number = float(value)
    if math.isnan(number) or (finite and math.isinf(number)):
        raise error(field, f'expected a {"finite " if finite else ""}number, got {value!r}')
    if positive and not number > 0.0:
        raise error(field, f'expected a value > 0, got {value!r}')
    if nonnegative and number < 0.0:
        raise error(field, f'expected a value >= 0, got {value!r}')
    return number
