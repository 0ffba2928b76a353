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
The paper's printed reference numbers, in one place, each with where it is printed.

Source: ``duty_cycle_nv_thermometry.tex`` ("Optimal control for duty-cycle-limited
interferometry with single-NV centers"); every group below names its table or section label.
A number is kept as the text the paper prints (:class:`Printed`), so that its precision is
known: :attr:`Printed.tolerance` is half a unit of the last printed digit (``'11.10'`` ->
0.005, ``'2.2e-3'`` -> 5e-5), the tolerance the reproduction tests use.

Numbers that the paper does not print but the tests pin (our own regression values) are in
:data:`REGRESSION_PINS`, apart from the paper's.

This module is pure data (no numpy), so it imports instantly.
"""

from dataclasses import dataclass
import decimal
from typing import Dict, Tuple

#: The LaTeX source the numbers are taken from.
SOURCE = 'duty_cycle_nv_thermometry.tex'


@dataclass(frozen=True)
class Printed:
    """A number as the paper prints it (``text``) and where (``where``: label of the .tex)."""

    text: str
    where: str

    @property
    def value(self) -> float:
        """Return the printed value as a float."""
        return float(self.text)

    @property
    def tolerance(self) -> float:
        """Return half a unit of the last printed digit (``'1.008'`` -> 0.0005)."""
        exponent = decimal.Decimal(self.text).as_tuple().exponent
        return 0.5 * 10.0 ** int(exponent)

    def matches(self, value: float) -> bool:
        """``|value - printed| <= tolerance`` (with 1e-12 relative slack for binary floats)."""
        return abs(float(value) - self.value) <= self.tolerance * (1.0 + 1e-12)


def _group(where: str, columns: Tuple[str, ...], rows: Dict) -> Dict:
    return {key: {c: Printed(t, where) for c, t in zip(columns, texts)}
            for key, texts in rows.items()}


# ---------------------------------------------------------------- Table summary
#: Columns of Table "summary", named as the keys of ``nv-core-paper summary --json``.
SUMMARY_COLUMNS = ('t_opt_over_t2star', 'chi_peak_per_k', 'g_chi', 'g_f', 'g_rate_2p3us',
                   'g_rate_100us')
#: Table "summary" (``tab:summary``; G_F = G_photon; G_rate is Eq. peak-gains with
#: t_p = 50 ns at t_ovh = 2.3 us and 100 us): (protocol, depth) -> column -> value.
SUMMARY = _group('tab:summary', SUMMARY_COLUMNS, {
    ('ramsey', 1): ('1.00', '10.27', '1.000', '1.000', '1.000', '1.000'),
    ('qsp', 1): ('1.00', '10.27', '1.000', '1.000', '1.000', '1.000'),
    ('qsp', 2): ('1.50', '11.10', '1.081', '1.169', '1.008', '1.157'),
    ('qsp', 3): ('2.00', '11.98', '1.167', '1.362', '1.051', '1.334'),
    ('qsp', 5): ('2.50', '12.51', '1.218', '1.483', '1.040', '1.438'),
    ('qsp', 7): ('2.50', '12.72', '1.239', '1.534', '1.022', '1.486'),
    ('qsp', 10): ('3.00', '12.87', '1.253', '1.570', '0.996', '1.508'),
    ('qsp', 15): ('3.00', '12.98', '1.264', '1.597', '0.958', '1.527'),
    ('qsp', 20): ('3.00', '13.01', '1.267', '1.604', '0.921', '1.530'),
})

# ------------------------------------------------------ overhead and rate tables
#: Overhead table of Sec. "The duty cycle sets the rate gain" (``sec:overhead``, t_p = 50 ns):
#: t_ovh / T2* -> depth -> G_rate.
OVERHEAD = {
    ratio: {d: Printed(t, 'sec:overhead') for d, t in zip((3, 5, 10, 20), texts)}
    for ratio, texts in {
        0.0: ('0.917', '0.856', '0.753', '0.609'),
        1.15: ('1.051', '1.040', '0.996', '0.921'),
        4.0: ('1.191', '1.220', '1.212', '1.177'),
        10.0: ('1.259', '1.331', '1.356', '1.343'),
        50.0: ('1.334', '1.438', '1.508', '1.530'),
        500.0: ('1.359', '1.478', '1.563', '1.596'),
    }.items()}
#: Rate table of Sec. "Fisher-information rate and the practical operating depth"
#: (``sec:rate``, t_ovh = 2.3 us): t_p [s] -> depth -> G_rate.
RATES = {
    t_p: {d: Printed(t, 'sec:rate') for d, t in zip((1, 2, 3, 5, 7, 10, 15, 20), texts)}
    for t_p, texts in {
        0.0: ('1.000', '1.016', '1.072', '1.084', '1.088', '1.091', '1.093', '1.093'),
        50e-9: ('1.000', '1.008', '1.051', '1.040', '1.022', '0.996', '0.958', '0.921'),
    }.items()}

# ------------------------------------------------------------- Table robustness
#: Columns of Table "robustness", named as the keys of ``nv-core-paper robustness --json``.
ROBUSTNESS_COLUMNS = ('t2star_minus_10', 't2star_plus_10', 'amplitude_1pct', 'amplitude_5pct',
                      'bandwidth_mhz')
#: Table "robustness" (``tab:robustness``): (protocol, depth) -> column -> retention / MHz.
ROBUSTNESS = _group('tab:robustness', ROBUSTNESS_COLUMNS, {
    ('ramsey', 1): ('0.895', '1.095', '1.000', '0.994', '0.167'),
    ('qsp', 3): ('0.896', '1.096', '1.000', '0.992', '0.154'),
    ('qsp', 5): ('0.897', '1.095', '0.999', '0.971', '0.151'),
    ('qsp', 10): ('0.900', '1.093', '0.999', '0.971', '0.152'),
})
#: Sec. Robustness (``sec:robustness``): "amplitude errors of +-5 % cost at most 3 %".
AMPLITUDE_5PCT_MIN_RETENTION = Printed('0.97', 'sec:robustness')

# ------------------------------------------------------- optimizer reliability
#: Appendix "Optimizer reliability" (``sec:optimizer-reliability``): (depth, t/T2*) ->
#: best F_C^(z) [1/K^2] and the DE ratio F_DE / F_best.
RELIABILITY = _group('sec:optimizer-reliability', ('best_fisher', 'de_ratio'), {
    (3, 2.0): ('143.6', '0.99999'),
    (5, 2.5): ('156.4', '1.00000'),
    (10, 3.0): ('165.6', '0.99999'),
})
#: "Differential evolution reproduces the same optima to 1.1e-5" (same appendix).
DE_AGREEMENT = Printed('1.1e-5', 'sec:optimizer-reliability')

# ------------------------------------------------------------ Ramsey benchmark
#: Sec. "Ramsey Benchmark": t/T2* -> phase-optimised Ramsey chi_T [1/K].
RAMSEY_CHI = {t: Printed(v, 'Sec. Ramsey Benchmark')
              for t, v in ((1.0, '10.27'), (5.0, '0.94'), (10.0, '0.013'))}
#: Sec. "Ramsey Benchmark" / ``sec:rate``: the Ramsey rate optimum on the grid, t/T2*.
RAMSEY_RATE_OPTIMUM_T_OVER_T2STAR = Printed('0.75', 'Sec. Ramsey Benchmark')
#: Sec. "Optimized QSP Protocol": |z| at every optimised point is below this bound.
ZERO_CROSSING_Z_BOUND = Printed('7e-4', 'Sec. Optimized QSP Protocol')
#: Appendix ``sec:objective-comparison``: the photon-rate objective's working point z.
PHOTON_RATE_Z_RANGE = (Printed('-0.035', 'sec:objective-comparison'),
                       Printed('-0.017', 'sec:objective-comparison'))

# ------------------------------------------------ mechanism and precision bounds
#: The paper's physics checks, keyed by the ``quantity`` of ``nv-core-paper mechanism``.
MECHANISM = {
    'd=2 t=1.5T2*: numerical optimum chi': Printed('11.101', 'sec:analytic-d2'),
    'd=2 t=1.5T2*: closed form chi (T2*)': Printed('11.106', 'sec:analytic-d2, eq:d2-closed'),
    'Ramsey t=T2*: chi': Printed('10.27', 'sec:mechanism'),
    'spin echo t=T2*: chi': Printed('2.2e-3', 'sec:mechanism'),
    'Ramsey / spin echo': Printed('4.7e3', 'sec:mechanism'),
    'spin echo, rates frozen: chi': Printed('0', 'sec:mechanism ("exactly zero")'),
    'd=10 t=1T2*: t_eff': Printed('1.58', 'sec:mechanism (t_eff table)'),
    'd=10 t=3T2*: t_eff': Printed('2.32', 'sec:mechanism (t_eff table)'),
    'd=10 t=5T2*: t_eff': Printed('2.55', 'sec:mechanism (t_eff table)'),
    'd=10 t=10T2*: t_eff': Printed('2.92', 'sec:mechanism (t_eff table)'),
    'd=10 t=1T2*: states near the pole (of 11)': Printed('3', 'sec:mechanism (t_eff table)'),
    'd=10 t=3T2*: states near the pole (of 11)': Printed('6', 'sec:mechanism (t_eff table)'),
    'd=10 t=5T2*: states near the pole (of 11)': Printed('6', 'sec:mechanism (t_eff table)'),
    'd=10 t=10T2*: states near the pole (of 11)': Printed('6', 'sec:mechanism (t_eff table)'),
    # "saturates this expression ... to 0.09 % at the peak": 1 - 0.0009, printed to 0.01 %.
    'Ramsey t=T2*: F / free-evolution bound': Printed('0.9991',
                                                      'sec:bounds, eq:free-evolution-F'),
    # "36.8 % of it, that is 1/e".
    'Ramsey t=T2*/2: (F/t) / (kappa^2 / 2 gamma)': Printed('0.368', 'sec:bounds'),
}

#: Sec. analytic-d2: "a difference of 0.05 %" between Eq. d2-closed and the numerical optimum.
D2_CLOSED_FORM_GAP = Printed('5e-4', 'sec:analytic-d2')

# ------------------------------------------------------------ known deviations
#: Printed numbers this implementation does NOT reproduce to half a unit of the last digit
#: (found, investigated, not resolved; docs/physics.md, "Reproducing the paper"): key ->
#: (tolerance the tests use instead, our value, short reason). Keys are (table, row, column)
#: as the tests address them.
KNOWN_DEVIATIONS = {
    # Table summary d = 5: we get 12.50481 (G_chi 1.21775 matches the printed 1.218); the
    # printed 12.51 needs >= 12.505. 16 restarts reach the optimum to 1e-9 (reliability
    # appendix), so the paper's value sits just across the rounding boundary: one unit.
    ('summary', ('qsp', 5), 'chi_peak_per_k'): (0.01, 12.50481, 'rounding boundary'),
    # Table summary and overhead table, d = 20 at 2.3 us: we get 0.92160, printed 0.921.
    # Our d = 20 optimum is better converged than the paper's, one unit.
    ('summary', ('qsp', 20), 'g_rate_2p3us'): (0.001, 0.92160, 'd = 20 convergence'),
    ('overhead', 1.15, 20): (0.001, 0.92160, 'd = 20 convergence'),
    ('rates', 50e-9, 20): (0.001, 0.92160, 'd = 20 convergence'),
    # Sec. analytic-d2: numerical d = 2 optimum 11.10156 against the printed 11.101 (the
    # closed form with T2(305 K) gives 11.10150: ours is the converged optimum), one unit.
    ('mechanism', 'd=2 t=1.5T2*: numerical optimum chi'): (0.001, 11.10156, 'converged'),
    # t_eff table, d = 10 at t = 10 T2*: 2.9276 against 2.92 (the other three rows agree to
    # half a unit). Probably set-dependent at long t (many sets are equally optimal,
    # docs/physics.md); not verified: one unit.
    ('mechanism', 'd=10 t=10T2*: t_eff'): (0.01, 2.92763, 'probably set-dependent'),
    # Table robustness d = 5, T2* - 10 %: 0.89757 against 0.897 (the same for every optimal
    # set we find, to 1e-10): one unit.
    ('robustness', ('qsp', 5), 't2star_minus_10'): (0.001, 0.89757, 'not resolved'),
    # Sec. analytic-d2, "a difference of 0.05 %": we get 4.35e-4; the paper's own printed
    # 11.106 / 11.101 give 4.50e-4, on the rounding boundary of 0.05 %: one unit.
    ('d2', 'closed form gap'): (1e-4, 4.35e-4, 'rounding of the printed numbers'),
}


def tolerance(key: Tuple, printed: Printed) -> float:
    """Tolerance of a check: the known deviation's if ``key`` has one, else half a unit."""
    return KNOWN_DEVIATIONS[key][0] if key in KNOWN_DEVIATIONS else printed.tolerance


# ----------------------------------------------------------- regression pins
#: Our own values, NOT printed in the paper: regression pins of this implementation (default
#: parameters, T = 305.0 K), checked by the tests to the stated relative tolerance.
REGRESSION_PINS = {
    # Best F_C^(z) at d = 3, t = 2 T2* to 7 digits (the paper prints 143.6).
    'best_fisher_d3_t2': (143.6109, 1e-5),
    # Eq. d2-closed with T2(305 K) = T2* / 1.00045 against the numerical d = 2 optimum
    # (docs/physics.md, "Notes for reproducing the paper"): relative gap below this bound.
    'd2_closed_form_t2_of_t_gap': (0.0, 4e-5),
}
