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
The ROS-free command of the sampler, ``python -m nv_core.simulation sample``.

::

    python -m nv_core.simulation sample --program PROGRAM.json --temperature-k T \
        --shots N --batches B --seed S [--background-photons b] [--detuning-hz delta] \
        [--amplitude-error eps] [--t2-star-s T2]

prints ``{"histograms": [[n_0, n_1, ...], ...]}`` on stdout: one histogram per batch,
``n_k`` = shots with k photons, drawn by :class:`~nv_core.simulation.SimulatedSensor` at the
constant true temperature T with the generator ``numpy.random.default_rng(S)`` (the same
arguments give the same output). PROGRAM.json is a program's plain JSON form
(:meth:`~nv_core.programs.PulseProgram.from_json`); ``--shots`` defaults to its ``shots``,
``--batches`` to 1. A bad input prints one line ``error: ...`` on stderr and exits with
code 2. The sampler multiplies 3x3 matrices only, so the BLAS thread count does not matter.
"""

import argparse
import json
import sys
from typing import Optional, Sequence

from nv_core.command_line import OneLineParser, report_error
from nv_core.errors import NVCoreError
from nv_core.threads import limit_blas_threads


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the command."""
    parser = OneLineParser(prog='python -m nv_core.simulation',
                           description='ROS-free sampler of the simulated NV sensor.')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=OneLineParser)
    sample = sub.add_parser('sample', help='draw count histograms of a program')
    sample.add_argument('--program', required=True, help='program JSON file')
    sample.add_argument('--temperature-k', type=float, required=True,
                        help='true temperature [K]')
    sample.add_argument('--shots', type=int, default=None,
                        help="shots per batch (default: the program's)")
    sample.add_argument('--batches', type=int, default=1, help='number of batches (default 1)')
    sample.add_argument('--seed', type=int, required=True, help='seed of the generator')
    sample.add_argument('--background-photons', type=float, default=0.0,
                        help='mean background counts per shot (default 0)')
    sample.add_argument('--detuning-hz', type=float, default=0.0,
                        help='static detuning of the drive [Hz] (default 0)')
    sample.add_argument('--amplitude-error', type=float, default=0.0,
                        help='fractional error on every pulse angle beta (default 0)')
    sample.add_argument('--t2-star-s', type=float, default=None,
                        help="true T2* [s] (default: the paper's)")
    return parser


def _sample(args) -> dict:
    import numpy as np
    from nv_core.errors import SimulationError
    from nv_core.programs import PulseProgram
    from nv_core.simulation.sensor import Imperfections, SimulatedSensor
    from nv_core.simulation.trajectories import ConstantTrajectory

    try:
        with open(args.program, encoding='utf-8') as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise SimulationError('program', f'cannot read {args.program!r}: {exc}') from exc
    program = PulseProgram.from_json(text)
    if args.batches < 1:
        raise SimulationError('batches', f'expected an integer >= 1, got {args.batches}')
    if args.seed < 0:
        raise SimulationError('seed', f'expected an integer >= 0, got {args.seed}')
    imperfections = Imperfections(background_photons=args.background_photons,
                                  detuning_hz=args.detuning_hz,
                                  amplitude_error=args.amplitude_error,
                                  t2_star_s=args.t2_star_s)
    sensor = SimulatedSensor(ConstantTrajectory(args.temperature_k),
                             np.random.default_rng(args.seed), imperfections=imperfections)
    sensor.arm(program)
    return {'histograms': [sensor.run(args.shots).histogram.tolist()
                           for _ in range(args.batches)]}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command; return the exit code (0, or 2 after a one-line error on stderr)."""
    limit_blas_threads()
    try:
        result = _sample(build_parser().parse_args(argv))
    except NVCoreError as exc:
        return report_error(exc)
    json.dump(result, sys.stdout, separators=(',', ':'))
    sys.stdout.write('\n')
    return 0
