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
Bayesian inference of the temperature from photon counts.

The filter :class:`TemperatureFilter` (:mod:`~nv_core.inference.filter`: the posterior of each
batch's count histogram, :class:`UpdateReport`) and its parts: the adaptive grid
(:mod:`~nv_core.inference.grid`), the random-walk drift (:mod:`~nv_core.inference.drift`,
:func:`recommended_drift_k2_per_s`), the CUSUM jump check (:mod:`~nv_core.inference.jump`) and
the summary of the posterior (:mod:`~nv_core.inference.summary`, :class:`PosteriorSummary`);
:mod:`~nv_core.inference.diagnostics` (the Fisher-rate figures of merit of a program at an
estimate) and :mod:`~nv_core.inference.cli` (``python -m nv_core.inference estimate``).
"""

from nv_core.inference.drift import recommended_drift_k2_per_s
from nv_core.inference.filter import DEFAULT_GRID_POINTS, TemperatureFilter, UpdateReport
from nv_core.inference.summary import PosteriorSummary

__all__ = ['DEFAULT_GRID_POINTS', 'PosteriorSummary', 'recommended_drift_k2_per_s',
           'TemperatureFilter', 'UpdateReport']
