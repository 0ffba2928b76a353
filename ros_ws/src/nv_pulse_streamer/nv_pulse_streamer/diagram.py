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
The pulse timing diagram of one shot, drawn from the compiled sequence itself (ROS-free).

:func:`draw_shot` draws what the Pulse Streamer plays: per channel (laser, microwave switch,
I, Q, counter gate, sync) the level runs read back from the ``pulsestreamer.Sequence``
(:attr:`nv_pulse_streamer.compiler.CompiledProgram.played`, decoded from ``getData()``), in
programmed time [ns] from the start of the shot, so each channel appears earlier by its
delay (named on its row). The delays are drawn too: a channel with one has a dashed grey copy
of its trace shifted by it, what reaches the sample (the compiler's compensation shows as the
grey edges lining up across the rows). The microwave pulses are labelled with their rotation
(angle and axis, in units of pi), the free evolution between two pulse centres is marked tau'
(whole ns), and the first pulse's effective time (its switch's programmed edge plus the
delay) is shown. Nothing is modelled a second time: a test checks the drawn edges are the
sequence's.

Command line (the ``diagram`` verb of ``nv-pulse-streamer``, or ``python -m
nv_pulse_streamer.diagram``)::

    nv-pulse-streamer diagram PROGRAM.json [--config FILE] --out shot.png [--title TEXT]

``PROGRAM.json``: a program as :meth:`nv_core.programs.PulseProgram.to_json` writes it (e.g.
``library.build_program('qsp', depth=5).to_json()``); ``--config``: a parameter file of the driver
(:func:`nv_pulse_streamer.config.load_config`; default: the default configuration). Prints
one JSON object (``out``, ``protocol``, ``depth``, ``period_ns``, ``pulses``, ``steps``,
``runs``: per channel the number of constant-level runs);
a bad input prints one line ``nv-pulse-streamer diagram: error: ...`` and exits with code 2.
"""

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Any, Dict, List, Optional, Sequence, Tuple

from nv_core.errors import NVCoreError
from nv_core.programs import PulseProgram

from .compiler import compile_program, CompiledProgram
from .config import ANALOG_ROLES, HardwareConfig, load_config

#: The rows of the diagram, top to bottom, and their names.
ROWS = (('sync', 'sync'), ('laser', 'laser'), ('mw_switch', 'MW switch'), ('i', 'I'),
        ('q', 'Q'), ('counter_gate', 'counter gate'))
#: Name of the verb and of the program in error messages.
PROGRAM = 'nv-pulse-streamer diagram'
EXIT_BAD_INPUT = 2


def steps_of(compiled: CompiledProgram, role: str) -> Tuple[List[float], List[float]]:
    """Return the step line of ``role``: times [ns] and levels (the last held to the end)."""
    runs = compiled.played.runs[role]
    times = [float(start) for start, _, _ in runs] + [float(compiled.played.duration_ns)]
    levels = [float(level) for _, _, level in runs] + [float(runs[-1][2])]
    return times, levels


def rotation_label(beta_rad: float, axis_rad: float) -> str:
    """Return a pulse's label: angle and axis in units of pi (``0.5π x``, ``1π @0.25π``)."""
    angle = f'{abs(beta_rad) / math.pi:.3g}π'
    axis = math.remainder(axis_rad, 2 * math.pi) / math.pi
    if abs(axis) < 5e-4:
        return f'{angle} x'
    return f'{angle} @{axis:.3g}π'


def draw_shot(compiled: CompiledProgram, config: HardwareConfig, title: Optional[str] = None):
    """Return the matplotlib figure of one shot of ``compiled`` (one row per channel)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(ROWS), 1, sharex=True, figsize=(10, 6.5),
                             gridspec_kw={'hspace': 0.15})
    lines, at_sample = {}, {}
    for ax, (role, name) in zip(axes, ROWS):
        times, levels = steps_of(compiled, role)
        colour = 'C0' if role in ANALOG_ROLES else 'k'
        (lines[role],) = ax.step(times, levels, where='post', color=colour, lw=1.0)
        delay = config.delay_ns(role)
        if delay:
            (at_sample[role],) = ax.step([t + delay for t in times], levels, where='post',
                                         color='0.6', lw=0.8, ls='--', zorder=1)
        ax.set_ylabel(f'{name}\n(delay {delay} ns)' if delay else name, rotation=0,
                      ha='right', va='center', fontsize=8)
        if role not in ANALOG_ROLES:
            ax.set_yticks([])
        if role in ANALOG_ROLES:
            # Volts, scaled to the largest level played on the channel.
            top = max(max(abs(v) for v in levels), 1e-3)
            ax.axhline(0.0, color='0.7', lw=0.5)
            ax.set_ylim(-1.3 * top, 1.3 * top)
            ax.set_yticks([-top, top])
            ax.set_yticklabels([f'{-top:.3g} V', f'{top:.3g} V'], fontsize=6)
        else:
            ax.set_ylim(-0.15, 1.9 if role == 'mw_switch' else 1.3)
        for side in ('top', 'right'):
            ax.spines[side].set_visible(False)
    mw = axes[[r for r, _ in ROWS].index('mw_switch')]
    delay = config.delay_ns('mw_switch')
    for k, pulse in enumerate(compiled.pulses):
        # Effective times: the switch is programmed ``delay`` earlier.
        centre = 0.5 * (pulse.on_ns + pulse.off_ns) - delay
        mw.text(centre, 1.15 if k % 2 == 0 else 1.55, rotation_label(pulse.beta_rad,
                                                                     pulse.axis_rad),
                ha='center', va='bottom', fontsize=7)
    centres = [0.5 * (p.on_ns + p.off_ns) - delay for p in compiled.pulses]
    for k, (a, b) in enumerate(zip(centres, centres[1:])):
        arrow = {'arrowstyle': '<->', 'lw': 0.6, 'color': 'C3'}
        mw.annotate('', (a, 0.5), (b, 0.5), arrowprops=arrow)
        if k == 0:
            mw.text(0.5 * (a + b), 0.6, f"τ' = {b - a:.0f} ns", ha='center', va='bottom',
                    fontsize=7, color='C3')
    axes[-1].set_xlabel('programmed time in the shot [ns] (each channel earlier by its delay; '
                        'dashed grey: at the sample, programmed + delay)')
    program = compiled.program
    axes[0].set_title(title or (
        f'{program.protocol} d={program.depth}: one shot of {compiled.period_ns} ns, '
        f'{len(compiled.pulses)} pulses, {compiled.steps} sequence steps'), fontsize=10)
    fig.subplots_adjust(left=0.14, right=0.98, top=0.93, bottom=0.09)
    fig.nv_lines = lines          # the drawn step line of each role (tests)
    fig.nv_at_sample = at_sample  # ... and of each delayed role, at the sample
    return fig


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROGRAM, description=(
        'Draw one shot of a pulse program as the Pulse Streamer plays it (per channel, ns).'))
    parser.add_argument('program', help='the program, as PulseProgram.to_json writes it')
    parser.add_argument('--config', help='a parameter file of the driver (default: the '
                        'default configuration)')
    parser.add_argument('--out', required=True, help='the PNG to write')
    parser.add_argument('--title', default='', help='the title (default: protocol, depth, '
                        'period, pulses, steps)')
    return parser


class _BadInput(Exception):
    """A bad argument or file: one line on stderr, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, its usage errors raised as :class:`_BadInput` (one line, no usage)."""

    def error(self, message: str) -> None:
        raise _BadInput(message)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the ``diagram`` verb; return the exit code."""
    parser = _parser()
    try:
        args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
        try:
            text = Path(args.program).read_text(encoding='utf-8')
        except OSError as error:
            raise _BadInput(f'{args.program}: {error.strerror or error}') from None
        program = PulseProgram.from_json(text)
        try:
            config = load_config(args.config) if args.config else HardwareConfig()
        except (NVCoreError, OSError, ValueError) as error:
            raise _BadInput(f'--config {args.config}: {error}') from None
        compiled = compile_program(program, config)
        out = Path(args.out)
        if not out.parent.is_dir():
            raise _BadInput(f'--out: no directory {out.parent}')
    except (_BadInput, NVCoreError, ValueError) as error:
        print(f'{PROGRAM}: error: {error}'.replace('\n', ' '), file=sys.stderr)
        return EXIT_BAD_INPUT
    import matplotlib.pyplot as plt

    fig = draw_shot(compiled, config, title=args.title or None)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    result: Dict[str, Any] = {
        'out': str(out), 'protocol': compiled.program.protocol,
        'depth': compiled.program.depth, 'period_ns': compiled.period_ns,
        'pulses': len(compiled.pulses), 'steps': compiled.steps,
        'runs': {role: len(compiled.played.runs[role]) for role, _ in ROWS}}
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
