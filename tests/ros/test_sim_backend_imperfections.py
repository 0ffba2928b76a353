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
The simulated backend node as a real process: lab imperfections, the interlock, the rate.

Each case starts the node through the ament index with the parameter under test and checks
what a consumer of its topics sees. The expected <sigma_z> of an imperfection is computed
through public core entry points (the propagation engine on a modified program or model),
not through the simulator's own code path; the observed one is estimated from the mean
photon count per shot of 2 x 10^7 shots.
"""

import math

from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS, reliable, STATUS_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core.analysis import scale_amplitude
from nv_core.angle_table import load_default_angle_table
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.photons import mean_photons
from nv_core.programs import ramsey
from nv_core.response import response
from nv_core.simulation import apply_limits, BackendLimits, microwave_duty
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
import pytest

T_TRUE_K = 305.0                 # the backend's default true temperature
SHOTS = 1_000_000                # shots per batch
BATCHES = 20                     # pooled batches: 2e7 shots, se(z) ~ 0.007
N0, N1 = DEFAULT_PARAMETERS.n0_photons, DEFAULT_PARAMETERS.n1_photons
RAMSEY = ramsey(2e-6).replace(shots=SHOTS)
QSP10 = load_default_angle_table().lookup(10, 3.0).program().replace(shots=SHOTS)
#: The backend runs the programs of the test's probe (``/nv_test_probe``, root namespace) and
#: of the sequencer (its default ``program_sources`` trusts only the sequencer).
TRUST_PROBE = ('-p', 'program_sources:=[nv_sequencer, /nv_test_probe]')


def _start_backend(ros_processes, ros_probe, *args):
    # Counts are volatile: wait until the probe's reader is matched with the backend's
    # writer, so that the first batches are not lost to discovery.
    counts = []
    counts_sub = ros_probe.node.create_subscription(PhotonCounts, '/nv/counts', counts.append,
                                                    COUNTS_QOS)
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p', 'time_scale:=0.0',
                                  *TRUST_PROBE, *args)
    ros_probe.spin_until(lambda: counts_sub.get_publisher_count() >= 1,
                         what='the backend matched with the probe')
    return backend, counts


def _status_inbox(ros_probe):
    return ros_probe.subscribe(ProgramStatus, '/nv/program_status', qos=STATUS_QOS)


def _send(ros_probe, publisher, program, program_id):
    ros_probe.wait_for_subscribers(publisher)
    publisher.publish(program_to_msg(program, program_id=program_id))


def _verdict(ros_probe, statuses, program_id):
    ros_probe.spin_until(lambda: any(s.program_id == program_id for s in statuses.messages),
                         what=f'the verdict on {program_id}')
    return [s for s in statuses.messages if s.program_id == program_id][0]


def _z_estimate(batches):
    """Return (z_hat, its standard error) from the pooled mean count per shot."""
    hist = {}
    for batch in batches:
        for k, n in enumerate(batch.count_histogram):
            hist[k] = hist.get(k, 0) + n
    shots = sum(hist.values())
    mean = sum(k * n for k, n in hist.items()) / shots
    variance = sum((k - mean) ** 2 * n for k, n in hist.items()) / (shots - 1)
    # nbar(z) = (n0 + n1) / 2 + z (n0 - n1) / 2, inverted.
    slope = 0.5 * (N0 - N1)
    return (mean - 0.5 * (N0 + N1)) / slope, math.sqrt(variance / shots) / slope


def test_the_count_model_is_linear_in_z():
    # The inversion in _z_estimate is the readout model's mean.
    for z in (-1.0, -0.3677, 0.0, 0.5, 1.0):
        assert math.isclose(float(mean_photons(z)), 0.5 * (N0 + N1) + 0.5 * z * (N0 - N1),
                            rel_tol=1e-12)


def _nominal(program):
    return float(response(program, T_TRUE_K).z)


def _detuned(delta_hz):
    return lambda program: float(response(
        program.replace(mw_frequency_hz=program.mw_frequency_hz + delta_hz), T_TRUE_K).z)


def _amplitude(eps):
    return lambda program: float(response(scale_amplitude(program, eps), T_TRUE_K).z)


def _t2_star(t2_s):
    params = DEFAULT_PARAMETERS.replace(t2_star_s=t2_s,
                                        t2_min_s=min(DEFAULT_PARAMETERS.t2_min_s, t2_s))
    return lambda program: float(response(program, T_TRUE_K, params=params).z)


@pytest.mark.parametrize('args, program, expected, seed', [
    pytest.param((), RAMSEY, _nominal, 11, id='control'),
    pytest.param(('-p', 'amplitude_error:=0.3'), RAMSEY, _amplitude(0.3), 12,
                 id='amplitude_error'),
    pytest.param(('-p', 'true_t2_star_s:=0.000001'), RAMSEY, _t2_star(1e-6), 13,
                 id='true_t2_star_s'),
    pytest.param(('-p', 'detuning_hz:=30000.0'), QSP10, _detuned(3e4), 14, id='detuning_hz'),
])
def test_an_imperfection_shifts_z_as_the_engine_predicts(args, program, expected, seed,
                                                         ros_processes, ros_probe):
    backend, counts = _start_backend(ros_processes, ros_probe, '-p', f'seed:={seed}', *args)
    statuses = _status_inbox(ros_probe)
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    _send(ros_probe, publisher, program, 'probe/imperfect')
    verdict = _verdict(ros_probe, statuses, 'probe/imperfect')
    assert verdict.accepted, verdict.reason
    ros_probe.spin_until(lambda: len(counts) >= BATCHES, what=f'{BATCHES} batches')
    batches = counts[:BATCHES]
    for batch in batches:
        assert batch.program.content_hash == program.content_hash()
        assert batch.shots == sum(batch.count_histogram) == SHOTS
    z_hat, se = _z_estimate(batches)
    z_expected, z_nominal = expected(program), _nominal(program)
    assert 0.004 < se < 0.012                         # 2e7 shots: ~0.007
    assert abs(z_hat - z_expected) < 4.0 * se, (z_hat, z_expected, se)
    if expected is not _nominal:
        assert abs(z_expected - z_nominal) > 10.0 * se, (z_expected, z_nominal, se)
        assert abs(z_hat - z_nominal) > 10.0 * se, (z_hat, z_nominal, se)
    assert backend.returncode is None


def test_the_microwave_duty_ceiling_rejects_qsp_and_accepts_ramsey(ros_processes, ros_probe):
    deep, plain = QSP10.replace(shots=1000), RAMSEY.replace(shots=1000)
    assert microwave_duty(deep) > 0.05 > microwave_duty(plain)       # 0.0621, 0.0227
    backend, counts = _start_backend(ros_processes, ros_probe, '-p', 'microwave_duty_max:=0.05')
    statuses = _status_inbox(ros_probe)
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    _send(ros_probe, publisher, deep, 'probe/deep')
    verdict = _verdict(ros_probe, statuses, 'probe/deep')
    assert (verdict.accepted, verdict.field) == (False, 'microwave_duty')
    assert f'{microwave_duty(deep):.6g} exceeds the ceiling 0.05' in verdict.reason
    ros_probe.spin_for(0.3)
    assert len(counts) == 0
    _send(ros_probe, publisher, plain, 'probe/plain')
    verdict = _verdict(ros_probe, statuses, 'probe/plain')
    assert verdict.accepted, verdict.reason
    assert verdict.reason == ''
    ros_probe.spin_until(lambda: len(counts) >= 3, what='3 batches of the Ramsey program')
    assert {c.program.content_hash for c in counts} == {plain.content_hash()}
    assert backend.returncode is None


def test_with_stretch_the_microwave_duty_ceiling_stretches_qsp(ros_processes, ros_probe):
    deep = QSP10.replace(shots=1000)
    stretched = apply_limits(deep, BackendLimits(microwave_duty_max=0.05,
                                                 on_duty_violation='stretch'))
    assert stretched.stretch_factor > 1.2                             # 0.0621 / 0.05
    assert math.isclose(stretched.microwave_duty, 0.05, rel_tol=1e-9)
    backend, counts = _start_backend(ros_processes, ros_probe, '-p', 'microwave_duty_max:=0.05',
                                     '-p', 'stretch_on_duty_violation:=1')
    statuses = _status_inbox(ros_probe)
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    _send(ros_probe, publisher, deep, 'probe/deep')
    verdict = _verdict(ros_probe, statuses, 'probe/deep')
    assert verdict.accepted, verdict.reason
    assert verdict.reason == (
        f'accepted; idle stretched: t_dose_s {deep.t_dose_s:.6g} -> '
        f'{stretched.program.t_dose_s:.6g} s (cycle x {stretched.stretch_factor:.6g}) to meet '
        'microwave_duty_max 0.05')
    ros_probe.spin_until(lambda: len(counts) >= 3, what='3 batches of the stretched program')
    for batch in counts[:3]:
        assert batch.program.content_hash == stretched.content_hash
        assert batch.program.t_dose_s == stretched.program.t_dose_s
        assert math.isclose(batch.lab_time_end_s - batch.lab_time_start_s,
                            1000 * stretched.cycle_time_s, rel_tol=1e-9)
        assert not math.isclose(batch.lab_time_end_s - batch.lab_time_start_s,
                                1000 * deep.cycle_time_s, rel_tol=1e-3)
    assert backend.returncode is None


def test_below_one_program_per_second_a_burst_gets_one_accepted(ros_processes, ros_probe):
    # One program per 100 s: the verdicts do not depend on how fast the machine is.
    programs = [ramsey(tau_s, shots=1000) for tau_s in (1e-6, 2e-6, 3e-6, 4e-6, 5e-6)]
    assert len({p.content_hash() for p in programs}) == 5
    backend, counts = _start_backend(ros_processes, ros_probe, '-p', 'max_programs_per_s:=0.01')
    statuses = _status_inbox(ros_probe)
    # Keep-last-10: the whole burst reaches the backend (a keep-last-1 latch would coalesce).
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program',
                                    qos=reliable(10, latched=True))
    ros_probe.wait_for_subscribers(publisher)
    for index, program in enumerate(programs):
        publisher.publish(program_to_msg(program, program_id=f'probe/{index}'))
    verdicts = [_verdict(ros_probe, statuses, f'probe/{index}') for index in range(5)]
    assert verdicts[0].accepted, verdicts[0].reason
    for verdict in verdicts[1:]:
        assert (verdict.accepted, verdict.field) == (False, 'program')
        assert 'max_programs_per_s 0.01' in verdict.reason
        assert 'at most 1 program within 100 s' in verdict.reason
    # Every verdict is in: batches from now on still run the first program.
    seen = len(counts)
    ros_probe.spin_until(lambda: len(counts) >= seen + 3, what='3 more batches')
    assert {c.program.content_hash for c in counts} == {programs[0].content_hash()}
    assert {c.program.program_id for c in counts} == {'probe/0'}
    assert backend.returncode is None
