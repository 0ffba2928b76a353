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
The figures of ``nv-replay report`` (matplotlib, Agg), legible for a 4-minute demo and an hour.

The programs a run used are drawn the same way on every time axis: one coloured span per run
of batches of one protocol (protocol, depth and tau: a retune changes only the working point),
one legend entry per protocol; the fringe localisation's stages (programs ``stage<k>/<n>``)
as one shaded band; the retunes as small ticks along the bottom of one axis. Nothing is
written per program: a run of an hour has thousands of retunes. :func:`text_overlaps` finds
overlapping text in a figure (the tests' check, from matplotlib's own bounding boxes).
"""

import itertools
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from nv_recording.replay.reader import NS_PER_S, Recording
from nv_recording.replay.table import Table

#: The figures, in the order :func:`build_figures` returns them.
REPORT_FIGURES = ('estimate.png', 'width_vs_cramer_rao.png', 'fisher_rate.png',
                  'programs.png')
#: Colour of the localisation band.
LOCALISATION_COLOUR = '0.55'
#: A span narrower than this fraction of the run is drawn as a line.
NARROW = 0.004


def protocol_label(protocol: str, depth: int, tau_s: float) -> str:
    """Return the legend text of a protocol: ``qsp d=3, tau 1.33 us``."""
    return f'{protocol} d={depth}, tau {tau_s * 1e6:.3g} us'


def program_spans(changes: Sequence[Dict[str, Any]], end_s: Optional[float]
                  ) -> List[Dict[str, Any]]:
    """
    Return the runs of one protocol in ``changes`` (:meth:`Recording.program_changes`).

    Each span: ``start_s``, ``end_s`` (the next span's start, or ``end_s``), ``key``
    (protocol, depth, tau; ``None`` for the localisation), ``label``, ``programs`` (how many
    programs it ran: the first and its retunes). Consecutive stages of the localisation
    (``stage<k>/<n>``) make one span.
    """
    spans: List[Dict[str, Any]] = []
    for index, change in enumerate(changes):
        stop = changes[index + 1]['lab_time_s'] if index + 1 < len(changes) else end_s
        stage = str(change.get('program_id', '')).startswith('stage')
        key = None if stage else (change['protocol'], change['depth'], change['tau_s'])
        if spans and spans[-1]['key'] == key:
            spans[-1]['end_s'] = stop
            spans[-1]['programs'] += 1
            continue
        label = ('fringe localisation' if stage else
                 protocol_label(change['protocol'], change['depth'], change['tau_s']))
        spans.append({'start_s': change['lab_time_s'], 'end_s': stop, 'key': key,
                      'label': label, 'programs': 1})
    return spans


def retune_times(changes: Sequence[Dict[str, Any]]) -> List[float]:
    """Return the lab times of the retunes (programs ``retune/<n>``) in ``changes``."""
    return [c['lab_time_s'] for c in changes
            if str(c.get('program_id', '')).startswith('retune')]


class ProgramDrawing:
    """Draws the spans of :func:`program_spans` and the retune ticks on time axes."""

    def __init__(self, changes: Sequence[Dict[str, Any]], end_s: Optional[float]) -> None:
        self.spans = program_spans(changes, end_s)
        self.retunes = retune_times(changes)
        keys = list(dict.fromkeys(s['key'] for s in self.spans if s['key'] is not None))
        self.colours = {key: f'C{i % 10}' for i, key in enumerate(keys)}
        starts = [s['start_s'] for s in self.spans]
        ends = [s['end_s'] for s in self.spans if s['end_s'] is not None]
        self.duration = (max(ends) - min(starts)) if starts and ends else 0.0

    def colour(self, key: Any) -> str:
        """Return the colour of a span's key."""
        return LOCALISATION_COLOUR if key is None else self.colours[key]

    def spans_on(self, ax: Any, labelled: bool = False) -> None:
        """Shade ``ax`` with the spans; with ``labelled`` one legend entry per protocol."""
        seen = set()
        for span in self.spans:
            if span['end_s'] is None or span['end_s'] <= span['start_s']:
                continue
            key = span['key']
            label = None
            if labelled and key not in seen:
                seen.add(key)
                label = span['label']
            if key is None:
                ax.axvspan(span['start_s'], span['end_s'], facecolor=LOCALISATION_COLOUR,
                           alpha=0.25, hatch='//', edgecolor='0.4', lw=0, label=label)
            elif span['end_s'] - span['start_s'] < NARROW * self.duration:
                # A span too narrow to see as an area (a check block of one batch): a line.
                ax.axvline(span['start_s'], color=self.colour(key), alpha=0.45, lw=0.7,
                           label=label)
            else:
                ax.axvspan(span['start_s'], span['end_s'], color=self.colour(key), alpha=0.12,
                           lw=0, label=label)

    def retunes_on(self, ax: Any, labelled: bool = True) -> None:
        """Mark the retunes as short ticks along the bottom of ``ax``."""
        if not self.retunes:
            return
        ax.plot(self.retunes, np.full(len(self.retunes), 0.03), ls='', marker='|',
                markersize=5, markeredgewidth=0.6, color='k',
                alpha=0.5 if len(self.retunes) < 200 else 0.15,
                transform=ax.get_xaxis_transform(),
                label=f'retunes ({len(self.retunes)})' if labelled else None)


def _model_steps(changes: Sequence[Dict[str, Any]], end_s: Optional[float],
                 model: Dict[str, Tuple[float, float]]) -> Tuple[List[float], List[float],
                                                                 List[float]]:
    # The model's eta_T and its Ramsey reference per program, as steps over the changes.
    times, eta, ramsey = [], [], []
    for change in changes:
        value = model.get(change['content_hash'])
        times.append(change['lab_time_s'])
        eta.append(np.nan if value is None else value[0])
        ramsey.append(np.nan if value is None else value[1])
    if changes and end_s is not None:
        times.append(end_s)
        eta.append(eta[-1])
        ramsey.append(ramsey[-1])
    return times, eta, ramsey


def build_figures(recording: Recording, estimates: Table, fisher: Table,
                  model: Optional[Dict[str, Tuple[float, float]]] = None) -> Dict[str, Any]:
    """
    Return the figures of :data:`REPORT_FIGURES` (name -> matplotlib figure).

    ``model``: per program content hash, the model's eta_T of that program at the truth and
    that of the phase-optimised Ramsey reference (eta_T x sqrt(gain over Ramsey)) [K/sqrt(Hz)]
    (:func:`nv_recording.replay.report.summarise`'s ``programs``), drawn in fisher_rate.png.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    changes = recording.program_changes()
    end = recording.last_lab_end_s
    drawing = ProgramDrawing(changes, end)
    figures: Dict[str, Any] = {}

    t = estimates.floats('stamp_ns') / NS_PER_S
    mean = estimates.floats('mean_k')
    low, high = estimates.floats('credible_low_k'), estimates.floats('credible_high_k')
    truth_t = recording.truth.floats('stamp_ns') / NS_PER_S if len(recording.truth) else None
    truth = recording.truth.floats('temperature_k') if len(recording.truth) else None
    fig, (ax, ax_err) = plt.subplots(2, 1, sharex=True, figsize=(8, 6.5),
                                     gridspec_kw={'height_ratios': [3, 2]})
    drawing.spans_on(ax)
    if len(estimates):
        ax.fill_between(t, low, high, color='C0', alpha=0.3, step='post',
                        label='credible interval')
        ax.plot(t, mean, color='C0', lw=1, label='estimate')
    if truth is not None:
        ax.plot(truth_t, truth, color='k', lw=1, ls='--', label='truth')
    # The temperature axis spans the truth and the settled estimates, not the prior-wide
    # intervals of the first batches (which would flatten the whole run).
    span = np.concatenate([truth if truth is not None else np.zeros(0),
                           np.percentile(mean, [2, 98]) if len(estimates) else np.zeros(0)])
    if span.size:
        pad = max(0.15 * float(np.ptp(span)), 0.05)
        ax.set_ylim(float(span.min()) - pad, float(span.max()) + pad)
    ax.set(ylabel='temperature [K]',
           title='Estimate with its credible interval against the truth')
    ax.legend(loc='best', fontsize=8)
    drawing.spans_on(ax_err, labelled=True)
    drawing.retunes_on(ax_err)
    if len(estimates) and truth is not None:
        order = np.argsort(truth_t, kind='stable')
        at = np.interp(t, truth_t[order], truth[order])
        ax_err.fill_between(t, (low - at) * 1e3, (high - at) * 1e3, color='C0', alpha=0.3,
                            step='post')
        ax_err.plot(t, (mean - at) * 1e3, color='C0', lw=1)
        ax_err.axhline(0.0, color='k', lw=0.8, ls='--')
        half = np.median((high - low) / 2.0) * 1e3
        ax_err.set_ylim(-6.0 * half, 6.0 * half)
    ax_err.set(xlabel='lab time [s]', ylabel='estimate - truth [mK]')
    _legend_beside(ax_err)
    fig.tight_layout()
    figures['estimate.png'] = fig

    tf = fisher.floats('stamp_ns') / NS_PER_S
    fig, ax = plt.subplots(figsize=(8, 4.5))
    drawing.spans_on(ax)
    if len(fisher):
        ax.semilogy(tf, np.sqrt(fisher.floats('posterior_variance_k2')), label='posterior sd')
        ax.semilogy(tf, np.sqrt(fisher.floats('cramer_rao_variance_k2')), ls='--',
                    label='Cramér-Rao bound')
    ax.set(xlabel='lab time [s]', ylabel='width [K]',
           title='Posterior width against the Cramér-Rao bound')
    ax.legend(loc='best', fontsize=8)
    fig.tight_layout()
    figures['width_vs_cramer_rao.png'] = fig

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for axis in (ax1, ax2):
        drawing.spans_on(axis)
    if len(fisher):
        ax1.semilogy(tf, fisher.floats('info_per_second_k2_s'), color='C2', lw=1,
                     label='measured (at the estimate)')
        eta = fisher.floats('eta_t_k_sqrt_hz')
        ax2.semilogy(tf, eta, color='C3', lw=1, label='measured (at the estimate)')
        ax2.semilogy(tf, eta * np.sqrt(fisher.floats('gain_over_ramsey')), color='0.3',
                     lw=0.8, ls=':', label='Ramsey reference (measured)')
    if model:
        times, eta_model, ramsey_model = _model_steps(changes, end, model)
        ax2.step(times, eta_model, where='post', color='C3', lw=1.2, ls='--',
                 label='model, programs run (at the truth)')
        ax2.step(times, ramsey_model, where='post', color='0.3', lw=1.2, ls='-.',
                 label='model, Ramsey reference')
    ax1.set(ylabel='Fisher rate [1/(K^2 s)]', title='Fisher-information rate and eta_T')
    ax2.set(xlabel='lab time [s]', ylabel='eta_T [K/sqrt(Hz)]')
    if len(fisher):
        ax1.legend(loc='best', fontsize=8)
        ax2.legend(loc='best', fontsize=7)
    fig.tight_layout(h_pad=1.5)
    figures['fisher_rate.png'] = fig

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for axis in (ax1, ax2):
        drawing.spans_on(axis, labelled=axis is ax2)
    if changes:
        times = [c['lab_time_s'] for c in changes] + [end]
        ax1.step(times, [c['tau_s'] * 1e6 for c in changes] + [changes[-1]['tau_s'] * 1e6],
                 where='post', color='k', lw=1)
        ax2.step(times, [c['operating_temperature_k'] for c in changes]
                 + [changes[-1]['operating_temperature_k']], where='post', color='k', lw=1,
                 label='working point')
    drawing.retunes_on(ax2)
    protocols = len({s['key'] for s in drawing.spans if s['key'] is not None})
    ax1.set(ylabel='tau [us]', title=f'Programs run: {protocols} protocols, '
            f'{len(drawing.retunes)} retunes, {max(len(changes) - 1, 0)} changes')
    ax2.set(xlabel='lab time [s]', ylabel='working point [K]')
    _legend_beside(ax2)
    fig.tight_layout()
    figures['programs.png'] = fig
    return figures


def _legend_beside(ax: Any) -> None:
    # The protocols' legend to the right of the axis (it may hold several lines).
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=7,
                  borderaxespad=0.0)


def write_figures(recording: Recording, estimates: Table, fisher: Table, out: Any,
                  model: Optional[Dict[str, Tuple[float, float]]] = None) -> None:
    """Write the PNG figures of :data:`REPORT_FIGURES` into ``out``."""
    import matplotlib.pyplot as plt

    for name, fig in build_figures(recording, estimates, fisher, model).items():
        fig.savefig(out / name, dpi=100)
        plt.close(fig)


def text_overlaps(fig: Any) -> List[Tuple[str, str]]:
    """
    Return the pairs of visible, non-empty texts of ``fig`` whose bounding boxes overlap.

    The boxes are matplotlib's (``Text.get_window_extent`` with the figure's renderer, after
    a draw): tick labels, axis labels, titles, legend entries and any annotation. A tick label
    counts only where matplotlib draws it: its tick within the axis' view interval (a locator
    also makes ticks just outside, whose labels stay "visible" but are not drawn).
    """
    from matplotlib.text import Text

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    undrawn = set()
    for ax in fig.axes:
        for index, axis in enumerate((ax.xaxis, ax.yaxis)):
            low, high = sorted(axis.get_view_interval())
            slack = 1e-9 * max(abs(low), abs(high), 1e-300)
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                loc = tick.get_loc()
                if loc is None or not low - slack <= loc <= high + slack:
                    undrawn.update((id(tick.label1), id(tick.label2)))
    boxes = []
    for text in fig.findobj(Text):
        if (id(text) in undrawn or not text.get_visible()
                or not text.get_text().strip()):
            continue
        box = text.get_window_extent(renderer)
        if box.width > 0 and box.height > 0:
            boxes.append((text.get_text(), box))
    return [(a, b) for (a, box_a), (b, box_b) in itertools.combinations(boxes, 2)
            if box_a.overlaps(box_b)]
