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

"""Typed exceptions of nv_core, all under one root :class:`NVCoreError`."""


class NVCoreError(Exception):
    """Root of every error raised by nv_core."""


class ParameterError(NVCoreError, ValueError):
    """An :class:`~nv_core.parameters.NVParameters` field is out of its physical range."""


class ProgramError(NVCoreError, ValueError):
    """A pulse program is malformed; the message names the field and what was expected."""


class OptionError(NVCoreError, TypeError):
    """An unknown or ill-typed keyword option was passed to a solver or optimiser."""


class TableError(NVCoreError, ValueError):
    """A table of optimal angles is malformed or does not match the requested entry."""
