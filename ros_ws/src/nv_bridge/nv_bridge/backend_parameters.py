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
What every backend node shares: its limit and interlock parameters, the batch size, its sources.

The simulated backend and a hardware driver declare the same parameters for
:class:`nv_core.simulation.BackendLimits` (the same names, defaults, ranges and text), the
same ``shots_per_batch`` and the same ``program_sources``
(:class:`nv_bridge.program_sources.ProgramSources`), so a launch or parameter file moves from
one to the other unchanged.
"""

from typing import Any, Dict

from nv_bridge.node_runtime import ParameterSpec
from nv_bridge.program_sources import ANY_SOURCE, DEFAULT_SOURCES, PARAMETER, ProgramSources
from nv_core.errors import FieldError
from nv_core.programs import MAX_DEPTH, MAX_SHOTS
from nv_core.simulation import BackendLimits

#: The limit and interlock parameters of a backend node (read at start).
LIMIT_PARAMETERS = {
    'max_depth': ParameterSpec(MAX_DEPTH, 'Largest program depth accepted (backend limit).',
                               (1, MAX_DEPTH), read_only=True),
    'max_shots_per_batch': ParameterSpec(
        MAX_SHOTS, 'Largest shots of a program and of a batch (backend limit).',
        (1, MAX_SHOTS), read_only=True),
    'max_programs_per_s': ParameterSpec(
        100.0, 'Rate r of programs accepted (backend limit): at most floor(r) within any '
        '1 s for r >= 1, at most one within any 1 / r s for r < 1.',
        (1e-3, 1e6), read_only=True),
    'optical_duty_max': ParameterSpec(
        1.0, 'Interlock ceiling on the optical duty (t_init + t_read) / t_cyc (1: off).',
        (1e-6, 1.0), read_only=True),
    'microwave_duty_max': ParameterSpec(
        1.0, 'Interlock ceiling on the microwave duty n_p t_p / t_cyc (1: off).',
        (1e-6, 1.0), read_only=True),
    'stretch_on_duty_violation': ParameterSpec(
        0, 'Above a duty ceiling: 0 rejects the program, 1 stretches its idle time (t_dose_s).',
        (0, 1), read_only=True),
}

#: The batch size parameter of a backend node.
SHOTS_PER_BATCH = ParameterSpec(0, "Shots per published batch (0: the program's shots).",
                                (0, 1_000_000_000), read_only=True)


#: The trusted senders of programs (read at start).
SOURCE_PARAMETERS = {
    PARAMETER: ParameterSpec(
        list(DEFAULT_SOURCES), 'Nodes whose programs are run (others are rejected on '
        'program_status, field source): names relative to the namespace (nv_sequencer: '
        f"its sequencer) or absolute (/lab/script); ['{ANY_SOURCE}']: any sender.",
        read_only=True),
}


def build_sources(values: Dict[str, Any], namespace: str) -> ProgramSources:
    """Return the trusted senders of ``values['program_sources']`` for a node in ``namespace``."""
    return ProgramSources.from_parameter(values[PARAMETER], namespace)


def build_limits(values: Dict[str, Any]) -> BackendLimits:
    """Return the backend limits and interlock ceilings of the parameter values ``values``."""
    return BackendLimits(
        max_depth=values['max_depth'], max_shots_per_batch=values['max_shots_per_batch'],
        max_programs_per_s=values['max_programs_per_s'],
        optical_duty_max=values['optical_duty_max'],
        microwave_duty_max=values['microwave_duty_max'],
        on_duty_violation='stretch' if values['stretch_on_duty_violation'] else 'reject')


def check_shots_per_batch(values: Dict[str, Any]) -> None:
    """Raise :class:`nv_core.errors.FieldError` if ``shots_per_batch`` exceeds the limit."""
    if values['shots_per_batch'] > values['max_shots_per_batch']:
        raise FieldError('shots_per_batch', f'expected at most max_shots_per_batch '
                         f'({values["max_shots_per_batch"]}), got {values["shots_per_batch"]}')
