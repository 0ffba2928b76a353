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
The closed loop on the driver's simulated device converges as on the simulated backend.

ROS-free and seeded (deterministic): the sequencer's controller
(:class:`nv_core.closed_loop.LoopController`) and the estimator's filter
(:class:`nv_core.inference.TemperatureFilter`) run the loop of the node test
(tests/ros/test_pulse_streamer_node.py: a QSP d = 3 target with 10 ns pulses, search range
[300, 310] K, truth 305.3 K) for 80 batches of 20000 shots, once on
:class:`nv_core.simulation.SimulatedSensor` and once on
:class:`nv_pulse_streamer.device.PulseStreamerBackend` with the simulated Pulse Streamer and
counter (every program compiled, streamed, decoded, simulated). Over 40 seeds the final
z-scores (mean - truth) / std have mean 0 and spread 1 on both (the posterior is honest:
no bias from compiling), and the final widths agree.
"""

import math

import numpy as np
from nv_core.closed_loop import LoopConfig, LoopController
from nv_core.inference import TemperatureFilter
from nv_core.library import build_program
from nv_core.simulation import BackendLimits, make_trajectory, SimulatedSensor
from nv_pulse_streamer.config import HardwareConfig
from nv_pulse_streamer.device import PulseStreamerBackend
from nv_pulse_streamer.simulated_device import (make_sample, SimulatedCounter,
                                                SimulatedPulseStreamer)
import pytest

TRUE_K = 305.3
SEEDS = range(40)
BATCHES = 80
CONFIG = HardwareConfig(rabi_frequency_hz=50e6, iq_settle_s=2e-9, iq_hold_s=2e-9,
                        max_detuning_hz=15e6)
NO_RATE_LIMIT = BackendLimits(max_programs_per_s=math.inf)


def run_loop(backend_kind, seed):
    """Return (z-score, std, batches until tracking) of one loop run."""
    trajectory = make_trajectory('constant', temperature_k=TRUE_K)
    rng = np.random.default_rng(seed)
    if backend_kind == 'sim_backend':
        backend = SimulatedSensor(trajectory, rng, limits=NO_RATE_LIMIT)
    else:
        device = SimulatedPulseStreamer()
        counter = SimulatedCounter(device, make_sample(trajectory, rng), CONFIG)
        backend = PulseStreamerBackend(CONFIG, device, counter, limits=NO_RATE_LIMIT)
    target = build_program('qsp', depth=3, shots=20000, t_p_s=10e-9)
    controller = LoopController(LoopConfig(target=target, search_low_k=300.0,
                                           search_high_k=310.0))
    posterior = TemperatureFilter(300.0, 310.0)
    backend.arm(controller.start(0.0))
    tracking = None
    for index in range(BATCHES):
        batch = backend.run()
        posterior.update(backend.armed.program, batch.histogram,
                         lab_time_end_s=batch.lab_end_s)
        summary = posterior.summary()
        program = controller.on_estimate(summary, batch.lab_end_s)
        if tracking is None and controller.state == 'tracking':
            tracking = index
        if program is not None:
            backend.arm(program)
    return (summary.mean_k - TRUE_K) / summary.std_k, summary.std_k, tracking


@pytest.fixture(scope='module')
def runs():
    return {kind: np.array([run_loop(kind, seed) for seed in SEEDS], dtype=float)
            for kind in ('sim_backend', 'pulse_streamer')}


@pytest.mark.parametrize('kind', ['sim_backend', 'pulse_streamer'])
def test_the_final_estimates_are_unbiased_and_honest(runs, kind):
    z = runs[kind][:, 0]
    assert abs(z.mean()) < 3.5 / math.sqrt(len(z)), z.mean()        # no bias
    assert 0.7 < z.std() < 1.4, z.std()                               # std is honest
    assert np.all(np.abs(z) < 4.0)


def test_the_driver_loop_is_as_precise_and_as_fast_as_the_simulated_one(runs):
    simulated, driver = runs['sim_backend'], runs['pulse_streamer']
    assert np.median(driver[:, 1]) == pytest.approx(np.median(simulated[:, 1]), rel=0.1)
    assert np.all(np.isfinite(driver[:, 2]))                          # every run tracked
    # Batches until the hand-over (the ladder takes 18 or 22 on both).
    assert driver[:, 2].mean() == pytest.approx(simulated[:, 2].mean(), abs=2.0)
