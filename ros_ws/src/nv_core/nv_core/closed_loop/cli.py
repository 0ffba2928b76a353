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
The ROS-free command of the closed loop, ``python -m nv_core.closed_loop simulate``.

::

    python -m nv_core.closed_loop simulate --truth-k T [--seed S] [--lab-s L] [--shots N] \
        [--t-ovh-s X] [--step-at-s A --step-to-k B]

runs the loop as the nodes run it (:func:`nv_core.closed_loop.simulate.simulate_loop`:
simulated sensor, the estimator's filter, the sequencer's controller, batch by batch on the
lab clock) at the true temperature T [K] (inside the prior [295, 315] K), or T stepping to B
at lab time A, for L s of lab time (default 10) with the generator
``numpy.random.default_rng(S)`` (default seed 0; the same arguments give the same output),
the target ``auto`` for the per-shot overhead X = t_init + t_read + t_dead [s] (default
2.3e-6) with N shots per batch (default 1000), and prints one JSON object on stdout::

    {"locked_at_s": 1.07 or null, "state": "tracking", "final": {"mean_k", "std_k",
     "credible_low_k", "credible_high_k", "modes", "main_mode_probability"},
     "truth_end_k": ..., "batches": ..., "widened": ..., "relocalised": ...,
     "alias_handovers": ...}

(:meth:`~nv_core.closed_loop.simulate.LoopRun.to_dict`; what each count means:
:mod:`nv_core.closed_loop.simulate`). A bad input prints one line ``error: ...`` on stderr
and exits with code 2.
"""

import argparse
import json
import sys
from typing import Optional, Sequence

from nv_core.command_line import OneLineParser, report_error
from nv_core.errors import NVCoreError, OptionError
from nv_core.threads import limit_blas_threads

#: The library's argument names -> the command's options (for the error line).
_FLAGS = {'truth_k': '--truth-k', 'seed': '--seed', 'lab_s': '--lab-s', 'shots': '--shots',
          't_ovh_s': '--t-ovh-s', 'step_at_s': '--step-at-s', 'step_to_k': '--step-to-k',
          'step_at_s, step_to_k': '--step-at-s, --step-to-k'}


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the command."""
    parser = OneLineParser(prog='python -m nv_core.closed_loop',
                           description='ROS-free simulation of the closed loop.')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=OneLineParser)
    sim = sub.add_parser('simulate', help='run sensor, filter and controller on the lab clock')
    sim.add_argument('--truth-k', type=float, required=True,
                     help='true temperature [K], inside the prior [295, 315] K')
    sim.add_argument('--seed', type=int, default=0,
                     help='seed of numpy.random.default_rng (default 0)')
    sim.add_argument('--lab-s', type=float, default=10.0,
                     help='lab time of the run [s] (default 10)')
    sim.add_argument('--shots', type=int, default=None,
                     help="shots per batch (default 1000, the sequencer's)")
    sim.add_argument('--t-ovh-s', type=float, default=None,
                     help='per-shot overhead t_init + t_read + t_dead [s] of the auto '
                          'target (default 2.3e-6)')
    sim.add_argument('--step-at-s', type=float, default=None,
                     help='lab time of a step of the true temperature [s] (with --step-to-k)')
    sim.add_argument('--step-to-k', type=float, default=None,
                     help='true temperature after the step [K] (with --step-at-s)')
    return parser


def _flagged(error: NVCoreError) -> NVCoreError:
    # 'truth_k: ...' -> '--truth-k: ...': the error names the option the user typed.
    text = str(error)
    name, sep, rest = text.partition(': ')
    if sep and name in _FLAGS:
        return OptionError(f'{_FLAGS[name]}: {rest}')
    return error


def _simulate(args) -> dict:
    from nv_core.closed_loop.simulate import simulate_loop

    if args.seed < 0:
        raise OptionError(f'--seed: expected an integer >= 0, got {args.seed}')
    try:
        run = simulate_loop(args.truth_k, seed=args.seed, lab_s=args.lab_s, shots=args.shots,
                            t_ovh_s=args.t_ovh_s, step_at_s=args.step_at_s,
                            step_to_k=args.step_to_k)
    except NVCoreError as error:
        raise _flagged(error) from None
    return run.to_dict()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command; return the exit code (0, or 2 after a one-line error on stderr)."""
    limit_blas_threads()
    try:
        result = _simulate(build_parser().parse_args(argv))
    except NVCoreError as exc:
        return report_error(exc)
    json.dump(result, sys.stdout, separators=(',', ':'))
    sys.stdout.write('\n')
    return 0
