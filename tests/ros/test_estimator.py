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
The estimator node as a real process, with the simulated backend or batches from the probe.

The program is Ramsey with tau = 0.1 us (phase-optimised at 305 K): its fringe is longer than
the prior [303.5, 306.5] K, so the posterior is unimodal. Each test starts the nodes through
the ament index in a domain of its own and waits for messages with timeouts.
"""

import math
import signal

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS, RESULTS_QOS
from nv_bridge.to_msg import photon_counts_to_msg, program_to_msg
from nv_core.analysis import optimize_readout_phase
from nv_core.photons import sample_histogram
from nv_core.programs import ramsey
from nv_core.response import response
from nv_msgs_py.msg import FisherDiagnostics, PhotonCounts, TemperatureEstimate
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from sensor_msgs.msg import Temperature

TRUE_K = 305.0
PRIOR = ('-p', 'prior_low_k:=303.5', '-p', 'prior_high_k:=306.5')
#: Shots per batch: 10^4 shots of 2.5 us, 25 ms of lab time per batch.
SHOTS = 10_000
#: Shots after which the estimate has converged (sd ~ 0.024 K).
CONVERGED_SHOTS = 1_000_000
ESTIMATOR = 'nv_estimator'
#: The backend runs the programs of the test's probe (``/nv_test_probe``, root namespace) and
#: of the sequencer (its default ``program_sources`` trusts only the sequencer).
TRUST_PROBE = ('-p', 'program_sources:=[nv_sequencer, /nv_test_probe]')


def _program():
    return optimize_readout_phase(ramsey(1e-7, 0.0, shots=SHOTS)).program


def _lab_s(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class Outputs:
    """The estimator's topics, as seen by the probe."""

    def __init__(self, probe) -> None:
        self.probe = probe
        self.estimates, self.temperatures, self.fisher, self.diagnostics = [], [], [], []
        node = probe.node
        self._subs = [
            node.create_subscription(TemperatureEstimate, '/nv/estimate',
                                     self.estimates.append, RESULTS_QOS),
            node.create_subscription(Temperature, '/nv/temperature',
                                     self.temperatures.append, 10),
            node.create_subscription(FisherDiagnostics, '/nv/fisher', self.fisher.append,
                                     RESULTS_QOS),
            node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10),
        ]

    def _on_diagnostics(self, msg) -> None:
        if msg.status and msg.status[0].name == f'/nv/{ESTIMATOR}':
            self.diagnostics.append(msg.status[0])

    def matched(self) -> bool:
        return all(sub.get_publisher_count() >= 1 for sub in self._subs)

    def values(self, index: int = -1) -> dict:
        """Key/values of an estimator diagnostics message (the last by default)."""
        return {kv.key: kv.value for kv in self.diagnostics[index].values}

    def wait_for_shots(self, shots: int, after: int = 0, timeout: float = 30.0):
        self.probe.spin_until(
            lambda: any(e.shots_used >= shots for e in self.estimates[after:])
            and len(self.fisher) > 0, timeout, f'an estimate of {shots} shots')
        return [e for e in self.estimates[after:] if e.shots_used >= shots][0]

    def wait_for_diagnostics(self, condition, what: str, timeout: float = 20.0) -> dict:
        self.probe.spin_until(
            lambda: any(condition({kv.key: kv.value for kv in s.values})
                        for s in self.diagnostics), timeout, what)
        return next({kv.key: kv.value for kv in s.values} for s in self.diagnostics
                    if condition({kv.key: kv.value for kv in s.values}))


def _start_estimator(ros_processes, outputs, *args, name=ESTIMATOR):
    process = ros_processes.start('nv_estimator', 'nv-estimator', *PRIOR, *args, name=name)
    process.wait_for_log('estimator started')
    outputs.probe.spin_until(outputs.matched, what='the estimator matched with the probe')
    return process


def _start_backend(ros_processes, ros_probe, name='backend'):
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p', 'time_scale:=1.0',
                                  '-p', f'true_temperature_k:={TRUE_K}', *TRUST_PROBE,
                                  name=name)
    backend.wait_for_log('sim_backend started')
    return backend


def _send_program(ros_probe, program):
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    ros_probe.wait_for_subscribers(publisher)
    publisher.publish(program_to_msg(program, program_id='probe/ramsey-0.1us'))
    return publisher


def _assert_converged(estimate, outputs):
    # The truth within 5 posterior sd of the mean (a calibrated posterior misses it once in
    # ~1.7e6 runs); the message's outer (99.9 %) interval holds the 95 % one. Not the truth
    # inside the 95 % interval: which
    # batches an estimator gets depends on when it matched the backend, so the data differ
    # from run to run, and that check failed one run in 20 by construction (seen in CI).
    assert abs(estimate.mean_k - TRUE_K) < 5.0 * estimate.std_k, estimate
    assert estimate.outer_low_k <= estimate.credible_low_k <= estimate.credible_high_k \
        <= estimate.outer_high_k, estimate
    assert estimate.modes == 1
    assert estimate.main_mode_probability > 0.99
    assert estimate.std_k < 0.05
    assert math.isclose(estimate.credible_level, 0.95)


class BatchMaker:
    """PhotonCounts of the test program, sampled at the true temperature (seeded)."""

    def __init__(self, seed: int = 3) -> None:
        self.program = _program()
        self.z = float(response(self.program, TRUE_K).z)
        self.rng = np.random.default_rng(seed)
        self.span_s = SHOTS * self.program.cycle_time_s

    def batch(self, seq: int, instance: str = 'probe-a', lab_index=None):
        index = seq if lab_index is None else lab_index
        msg = photon_counts_to_msg(
            self.program, sample_histogram(self.z, SHOTS, self.rng), batch_seq=seq,
            backend_instance_id=instance, lab_time_start_s=index * self.span_s,
            lab_time_end_s=(index + 1) * self.span_s, program_id='probe')
        msg.header.frame_id = 'nv'
        return msg


def _counts_publisher(ros_probe):
    publisher = ros_probe.publisher(PhotonCounts, '/nv/counts', qos=COUNTS_QOS)
    ros_probe.wait_for_subscribers(publisher)
    return publisher


def test_estimate_converges_to_the_true_temperature(ros_processes, ros_probe):
    outputs = Outputs(ros_probe)
    estimator = _start_estimator(ros_processes, outputs)
    backend = _start_backend(ros_processes, ros_probe)
    _send_program(ros_probe, _program())
    estimate = outputs.wait_for_shots(CONVERGED_SHOTS)
    _assert_converged(estimate, outputs)
    # Stamped with the lab time of the last batch: a whole number of 25 ms batches (the
    # first batches may have gone before the estimator matched the backend).
    span = SHOTS * _program().cycle_time_s
    lab = _lab_s(estimate.header.stamp)
    assert lab > 0.0
    assert abs(lab / span - round(lab / span)) < 1e-6
    assert math.isclose(estimate.lab_time_used_s, estimate.shots_used / SHOTS * span,
                        rel_tol=1e-9)
    assert estimate.lab_time_used_s <= lab * (1.0 + 1e-9)
    assert estimate.header.frame_id == 'nv'
    assert estimate.content_hash == _program().content_hash()
    # sensor_msgs/Temperature: the estimate of the same stamp in Celsius, variance = std^2,
    # every temperature_period_s (0.1 s) of lab time.
    ros_probe.spin_until(lambda: len(outputs.temperatures) >= 4 and any(
        _lab_s(t.header.stamp) >= lab for t in outputs.temperatures), what='the Temperature')
    temperature = [t for t in outputs.temperatures if _lab_s(t.header.stamp) >= lab][0]
    ros_probe.spin_until(lambda: any(e.header.stamp == temperature.header.stamp
                                     for e in outputs.estimates), what='its estimate')
    same = [e for e in outputs.estimates if e.header.stamp == temperature.header.stamp][0]
    assert math.isclose(temperature.temperature, same.mean_k - 273.15, rel_tol=1e-12)
    assert math.isclose(temperature.variance, same.std_k ** 2, rel_tol=1e-12)
    steps = np.diff([_lab_s(t.header.stamp) for t in outputs.temperatures])
    assert np.all(steps >= 0.1 - 1e-9), steps
    assert np.all(steps < 0.1 + 4 * span), steps
    assert len(outputs.temperatures) < len(outputs.estimates)
    # Fisher diagnostics: with an estimate of the same stamp, every fisher_period_s (0.1 s)
    # of lab time for one program (the first estimate at least that long after the last).
    ros_probe.spin_until(lambda: any(_lab_s(f.header.stamp) >= lab for f in outputs.fisher),
                         what='the Fisher diagnostics')
    fisher = [f for f in outputs.fisher if _lab_s(f.header.stamp) >= lab][0]
    ros_probe.spin_until(lambda: any(e.header.stamp == fisher.header.stamp
                                     for e in outputs.estimates), what='its estimate')
    estimate = [e for e in outputs.estimates if e.header.stamp == fisher.header.stamp][0]
    stamps = [_lab_s(f.header.stamp) for f in outputs.fisher]
    steps = np.diff(stamps)
    assert steps.size >= 3 and np.all(steps >= 0.1 - 1e-9), steps
    assert np.all(steps < 0.1 + 4 * span), steps      # (a batch may reach it late or not)
    assert fisher.efficiency >= 0.9
    assert fisher.shots_used == estimate.shots_used
    assert math.isclose(fisher.temperature_k, estimate.mean_k, rel_tol=1e-12)
    assert math.isclose(fisher.posterior_variance_k2, estimate.std_k ** 2, rel_tol=1e-9)
    assert math.isclose(fisher.efficiency, fisher.cramer_rao_variance_k2
                        / fisher.posterior_variance_k2, rel_tol=1e-9)
    assert math.isclose(fisher.eta_t_k_sqrt_hz, 1.0 / math.sqrt(fisher.info_per_second_k2_s),
                        rel_tol=1e-12)
    assert math.isclose(fisher.duty_cycle, 1e-7 / 2.5e-6, rel_tol=1e-9)
    assert 0.0 < fisher.gain_over_ramsey < 0.1          # a short tau: far from the optimum
    # /diagnostics: the summary with the efficiency and eta, nothing rejected.
    values = outputs.wait_for_diagnostics(lambda v: 'efficiency' in v, 'diagnostics with '
                                          'the efficiency')
    assert values['rejected'] == '0'
    assert float(values['eta_t_k_sqrt_hz']) > 0.0
    assert estimator.returncode is None and backend.returncode is None


def test_publish_period_limits_the_rate_in_lab_time(ros_processes, ros_probe):
    outputs = Outputs(ros_probe)
    _start_estimator(ros_processes, outputs, '-p', 'publish_period_s:=0.09')
    publisher = _counts_publisher(ros_probe)
    maker = BatchMaker()
    for seq in range(12):                   # 12 batches of 25 ms: lab ends 0.025 .. 0.3 s
        publisher.publish(maker.batch(seq))
    outputs.wait_for_shots(9 * SHOTS)
    ros_probe.spin_for(0.3)
    # Published at the first batch, then at the first batch >= 0.09 s of lab time later:
    # lab ends 0.025, 0.125, 0.225 (0.3 is only 0.075 s after 0.225).
    stamps = [round(_lab_s(e.header.stamp), 6) for e in outputs.estimates]
    assert stamps == [0.025, 0.125, 0.225]
    assert [e.shots_used for e in outputs.estimates] == [SHOTS, 5 * SHOTS, 9 * SHOTS]


def test_bad_batches_are_rejected_and_the_node_goes_on(ros_processes, ros_probe):
    outputs = Outputs(ros_probe)
    estimator = _start_estimator(ros_processes, outputs)
    publisher = _counts_publisher(ros_probe)
    maker = BatchMaker()
    publisher.publish(maker.batch(0))
    for seq in (1, 2):                          # the histogram holds one shot less
        bad = maker.batch(seq)
        bad.shots = bad.shots + 1
        publisher.publish(bad)
    for seq in (3, 4):                          # tau_s = 0: unset, an invalid program
        bad = maker.batch(seq)
        bad.program.tau_s = 0.0
        publisher.publish(bad)
    backwards = maker.batch(5, lab_index=5)     # lab end before its start
    backwards.lab_time_end_s = backwards.lab_time_start_s - 1.0
    publisher.publish(backwards)
    publisher.publish(maker.batch(6))
    estimate = outputs.wait_for_shots(2 * SHOTS)
    assert estimate.shots_used == 2 * SHOTS     # batches 0 and 6 only
    values = outputs.wait_for_diagnostics(lambda v: v.get('rejected') == '5',
                                          'diagnostics with 5 rejected batches')
    assert (values['rejected.shots'], values['rejected.tau_s'],
            values['rejected.lab_time_end_s']) == ('2', '2', '1')
    assert values['batches'] == '2'
    assert values['gaps'] == '0'                # rejected batches are not lost batches
    log = estimator.log()
    assert log.count('rejected batch') == 3     # once per kind
    assert 'rejected batch 1' in log and 'the histogram holds 10000 shots' in log
    assert 'rejected batch 3' in log and 'tau_s: 0 means unset' in log
    assert estimator.returncode is None


def test_gaps_are_counted_and_a_restart_is_not_a_gap(ros_processes, ros_probe):
    outputs = Outputs(ros_probe)
    estimator = _start_estimator(ros_processes, outputs)
    publisher = _counts_publisher(ros_probe)
    maker = BatchMaker()
    for seq in (0, 1, 3, 6, 7):                 # two gaps, three batches lost
        publisher.publish(maker.batch(seq, 'backend-a'))
    # A new backend instance: batch_seq and its lab clock start again from 0.
    for seq in (0, 1, 2):
        publisher.publish(maker.batch(seq, 'backend-b'))
    publisher.publish(maker.batch(1, 'backend-b', lab_index=3))     # not after batch 2
    estimate = outputs.wait_for_shots(8 * SHOTS)
    assert estimate.shots_used == 8 * SHOTS     # the posterior is kept over the restart
    values = outputs.wait_for_diagnostics(lambda v: v.get('rejected') == '1',
                                          'diagnostics with the reordered batch')
    assert (values['gaps'], values['lost_batches'], values['restarts']) == ('2', '3', '1')
    assert values['rejected.batch_seq'] == '1'
    assert 'backend restarted: new instance backend-b' in estimator.log()


def test_a_restarted_estimator_starts_from_its_prior_and_converges_again(
        ros_processes, ros_probe):
    outputs = Outputs(ros_probe)
    first = _start_estimator(ros_processes, outputs, name='estimator-1')
    _start_backend(ros_processes, ros_probe)
    _send_program(ros_probe, _program())
    _assert_converged(outputs.wait_for_shots(CONVERGED_SHOTS // 2), outputs)
    assert first.stop(signal.SIGKILL) == -signal.SIGKILL
    seen = len(outputs.estimates)
    second = _start_estimator(ros_processes, outputs, name='estimator-2')

    def unseen_s(e):
        # Lab time of the stream (the backend runs on from lab time 0 at real time) that the
        # estimate's posterior has not seen.
        return e.header.stamp.sec + 1e-9 * e.header.stamp.nanosec - e.lab_time_used_s

    # The first estimator missed only the batches before it matched the backend; the
    # restarted one also the ~1 s it took to start. The probe may match it only after its
    # first estimates, so their shot count says little.
    missed = max(unseen_s(e) for e in outputs.estimates[:seen])

    def from_prior(e):
        return unseen_s(e) > missed + 0.5

    ros_probe.spin_until(lambda: any(from_prior(e) for e in outputs.estimates[seen:]),
                         what='an estimate of the restarted estimator')
    fresh = next(i for i, e in enumerate(outputs.estimates) if i >= seen and from_prior(e))
    estimate = outputs.wait_for_shots(CONVERGED_SHOTS // 2, after=fresh)
    _assert_converged(estimate, outputs)
    assert second.returncode is None


def test_a_new_prior_restarts_the_filter(ros_processes, ros_probe):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    outputs = Outputs(ros_probe)
    estimator = _start_estimator(ros_processes, outputs)
    publisher = _counts_publisher(ros_probe)
    maker = BatchMaker()
    for seq in range(3):
        publisher.publish(maker.batch(seq))
    outputs.wait_for_shots(3 * SHOTS)
    request = SetParameters.Request(parameters=[
        Parameter('prior_low_k', value=304.0).to_parameter_msg()])
    result = ros_probe.call(SetParameters, f'/nv/{ESTIMATOR}/set_parameters', request)
    assert result.results[0].successful, result.results[0].reason
    estimator.wait_for_log('restarted from the prior [304.0, 306.5] K')
    seen = len(outputs.estimates)
    publisher.publish(maker.batch(3))
    ros_probe.spin_until(lambda: len(outputs.estimates) > seen, what='an estimate')
    estimate = outputs.estimates[seen]
    assert estimate.shots_used == SHOTS             # from the new prior: one batch only
    assert estimate.credible_low_k >= 304.0
