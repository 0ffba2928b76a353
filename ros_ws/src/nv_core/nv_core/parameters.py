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
Physical parameters of the hydrogel nanodiamond NV sensor (SI units).

The defaults are those of the paper's Model section and of its table
"Physical scales and reference values" (``tab:units``):

* hydrogel volume phase transition: ``r_low_m`` = 350 nm, ``r_high_m`` = 550 nm,
  ``t_c_k`` = 305.15 K, ``k_per_k`` = 0.5 K^-1;
* dipolar transduction: ``b_ref_t`` = 0.27 mT at ``r_ref_m`` = 550 nm;
* NV ground state: D = 2 pi x 2.87 GHz, gamma_e = 2 pi x 28 GHz/T;
* decoherence: T1 = 100 us at T_ref = T_c, T2* = 2 us, beta = 0.02 K^-2,
  T2 floor 0.5 us;
* readout: n0 = 0.03 (bright, m_s = 0), n1 = 0.02 (dark, m_s = -1) photons per shot;
* operating point T_target = 305.0 K.
"""

from dataclasses import asdict, dataclass, fields, replace
import math
from typing import Any, Dict

from nv_core.errors import ParameterError

TWO_PI = 2.0 * math.pi
#: Reduced Planck constant [J s] (CODATA 2018, exact).
HBAR_J_S = 1.054571817e-34
#: Boltzmann constant [J/K] (CODATA 2018, exact).
K_B_J_PER_K = 1.380649e-23
#: 0 degrees Celsius in kelvin (``sensor_msgs/Temperature`` carries degrees Celsius).
ZERO_CELSIUS_K = 273.15

#: The paper's operating point T_target [K] (Eq. Ttarget); the default of every program and
#: optimisation, and ``NVParameters.t_target_k``.
T_TARGET_K = 305.0
#: The paper's cycle timing [s] (Sec. "Operating point, control parameters, and timing"):
#: initialisation 2 us, readout 300 ns, no dead time, no dose floor, 50 ns per pulse.
DEFAULT_T_INIT_S = 2.0e-6
DEFAULT_T_READ_S = 300e-9
DEFAULT_T_DEAD_S = 0.0
DEFAULT_T_DOSE_S = 0.0
DEFAULT_T_P_S = 50e-9
#: Fixed overhead per shot t_ovh = t_init + t_read + t_dead [s] (Eq. tovh): 2.3 us.
DEFAULT_OVERHEAD_S = DEFAULT_T_INIT_S + DEFAULT_T_READ_S + DEFAULT_T_DEAD_S


@dataclass(frozen=True)
class NVParameters:
    """
    Frozen, validated set of sensor parameters in SI units.

    Every field is checked in the constructor; an unphysical value raises
    :class:`~nv_core.errors.ParameterError` naming the field and the expected range.
    Use :meth:`replace` to derive a modified set (e.g. a miscalibrated T2*).
    """

    #: Swollen-state cap of the sigmoid: radius of the collapsed hydrogel [m].
    r_low_m: float = 350e-9
    #: Radius of the swollen hydrogel [m].
    r_high_m: float = 550e-9
    #: Critical temperature of the PNIPAM volume phase transition [K].
    t_c_k: float = 305.15
    #: Steepness of the volume phase transition [1/K].
    k_per_k: float = 0.5
    #: Dipolar field at the reference radius [T].
    b_ref_t: float = 0.27e-3
    #: Reference radius of the dipolar field model [m].
    r_ref_m: float = 550e-9
    #: Zero-field splitting D [rad/s].
    zfs_rad_s: float = TWO_PI * 2.87e9
    #: Electron gyromagnetic ratio gamma_e [rad/(s T)].
    gamma_e_rad_s_per_t: float = TWO_PI * 28e9
    #: Longitudinal relaxation time at the reference temperature [s].
    t1_base_s: float = 100e-6
    #: Reference temperature of the T1 calibration and of the T2(T) model [K]; T_c.
    t_ref_k: float = 305.15
    #: Transverse coherence time T2* at T_ref [s].
    t2_star_s: float = 2.0e-6
    #: Curvature of the T2(T) model [1/K^2].
    beta_per_k2: float = 0.02
    #: Floor of the T2(T) model [s].
    t2_min_s: float = 0.5e-6
    #: Mean detected photons per readout in the bright state m_s = 0.
    n0_photons: float = 0.03
    #: Mean detected photons per readout in the dark state m_s = -1.
    n1_photons: float = 0.02
    #: Operating temperature at which protocols are optimised and compared [K].
    t_target_k: float = T_TARGET_K

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(
                    f.name, f'must be a real number, got {value!r} ({type(value).__name__})')
            if not math.isfinite(value):
                raise ParameterError(f.name, f'must be finite, got {value!r}')
            object.__setattr__(self, f.name, float(value))
        positive = ('r_low_m', 'r_high_m', 't_c_k', 'k_per_k', 'b_ref_t', 'r_ref_m',
                    'zfs_rad_s', 'gamma_e_rad_s_per_t', 't1_base_s', 't_ref_k',
                    't2_star_s', 't2_min_s', 't_target_k')
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ParameterError(name, f'must be > 0, got {getattr(self, name)!r}')
        if self.r_high_m <= self.r_low_m:
            raise ParameterError(
                'r_high_m', f'must exceed r_low_m ({self.r_low_m!r} m), got {self.r_high_m!r}')
        if self.beta_per_k2 < 0.0:
            raise ParameterError('beta_per_k2', f'must be >= 0, got {self.beta_per_k2!r}')
        if self.t2_min_s > self.t2_star_s:
            raise ParameterError(
                't2_min_s', f'must not exceed t2_star_s ({self.t2_star_s!r} s), '
                f'got {self.t2_min_s!r}')
        if self.t2_star_s > 2.0 * self.t1_base_s:
            raise ParameterError(
                't2_star_s', f'must not exceed 2 * t1_base_s ({2.0 * self.t1_base_s!r} s), '
                f'got {self.t2_star_s!r}')
        if self.n0_photons <= 0.0 or self.n1_photons < 0.0:
            raise ParameterError(
                'n0_photons', f'must be > 0 and n1_photons >= 0, got '
                f'{self.n0_photons!r}, {self.n1_photons!r}')
        if self.n0_photons <= self.n1_photons:
            raise ParameterError(
                'n0_photons', f'(bright) must exceed n1_photons ({self.n1_photons!r}), '
                f'got {self.n0_photons!r}')
        # The hash of the (immutable) values, computed once: parameters key the caches of
        # the rates, which a single-temperature evaluation looks up several times.
        object.__setattr__(self, '_hash', hash(tuple(getattr(self, f.name) for f in fields(self))))

    def __hash__(self) -> int:
        return self._hash

    @property
    def contrast(self) -> float:
        """Optical spin contrast C = (n0 - n1) / (n0 + n1)."""
        return (self.n0_photons - self.n1_photons) / (self.n0_photons + self.n1_photons)

    @property
    def nbar0_photons(self) -> float:
        """
        Mean detected photons per readout at z = 0, n̄0 = (n0 + n1) / 2 (Eq. nbar0-C).

        The mean at any z, n̄(z) = n̄0 (1 + C z) (Eq. nbar), is
        :func:`nv_core.photons.mean_photons`.
        """
        return 0.5 * (self.n0_photons + self.n1_photons)

    def replace(self, **changes: Any) -> 'NVParameters':
        """Return a validated copy with some fields changed."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ParameterError('params', f'unknown NVParameters field(s): {sorted(unknown)}')
        return replace(self, **changes)

    def to_dict(self) -> Dict[str, float]:
        """Plain-dict form (JSON-serialisable)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Dict[str, Any]) -> 'NVParameters':
        """Build from a plain dict; unknown keys are rejected."""
        unknown = set(data) - {f.name for f in fields(cls)}
        if unknown:
            raise ParameterError('params', f'unknown NVParameters field(s): {sorted(unknown)}')
        return cls(**data)


#: The paper's parameter set.
DEFAULT_PARAMETERS = NVParameters()
