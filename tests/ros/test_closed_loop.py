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
The closed loop with real processes: sequencer + simulated backend + estimator.

The true temperature starts 0.6 K below the d = 10 target's working point (beyond one fringe
of it); the test drives it through ``sim/set_temperature`` (hold, then a ramp of 0.05 K/s
across the steep part of the hydrogel transition at T_c = 305.15 K) and compares every
published estimate with the truth the backend reports on ``sim/true_temperature`` (lab time).
"""

import bisect

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS, RESULTS_QOS
from nv_core.angle_table import load_default_angle_table
from nv_core.closed_loop import fringe_window_k, retune_program
from nv_core.inference import recommended_drift_k2_per_s
from nv_core.inference.diagnostics import fisher_diagnostics
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_msgs_py.msg import TemperatureEstimate
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import Temperature

#: Real-time loops driven by the probe's clock: alone, after the parallel part
#: (scripts/run_tests.sh).
pytestmark = pytest.mark.serial

T_C_K = 305.15
START_K = 305.0 - 0.6
RAMP_K_PER_S = 0.05
#: Seconds of hold after the fringe is localised, then of ramp (304.4 -> 305.4 K).
HOLD_S, RAMP_S = 3.0, 20.0
ZERO_C = 273.15


def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


class Truth:
    """The backend's true temperature against lab time, for any lab time of an estimate."""

    def __init__(self, messages) -> None:
        pairs = sorted((_stamp(m), m.temperature + ZERO_C) for m in messages)
        self.times = [t for t, _ in pairs]
        self.values = [v for _, v in pairs]

    def at(self, lab_s: float) -> float:
        i = bisect.bisect_left(self.times, lab_s)
        if i == 0:
            return self.values[0]
        if i == len(self.times):
            return self.values[-1]
        t0, t1 = self.times[i - 1], self.times[i]
        v0, v1 = self.values[i - 1], self.values[i]
        return v0 + (v1 - v0) * (lab_s - t0) / (t1 - t0)


def _target():
    return load_default_angle_table().lookup(10).program()


def test_the_loop_localises_the_fringe_then_follows_a_ramp(ros_processes, ros_probe):
    target = _target()
    low, high = fringe_window_k(target)
    assert not low <= START_K <= high                # beyond one fringe of the target
    info = fisher_diagnostics(retune_program(target, T_C_K), T_C_K).info_per_second_k2_s
    drift = recommended_drift_k2_per_s(RAMP_K_PER_S, info)
    estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
    truth = ros_probe.subscribe(Temperature, '/nv/sim/true_temperature', COUNTS_QOS)
    programs = ros_probe.subscribe(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
    setter = ros_probe.publisher(Temperature, '/nv/sim/set_temperature', COUNTS_QOS)
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p', 'time_scale:=1.0',
                                  '-p', f'true_temperature_k:={START_K}', '-p', 'seed:=9')
    estimator = ros_processes.start('nv_estimator', 'nv-estimator', '-p',
                                    f'drift_k2_per_s:={drift!r}')
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'protocol:=qsp',
                                    '-p', 'depth:=10', '-p', 'shots:=10000')
    sequencer.wait_for_log('fringe localised', timeout=40.0)
    localised = len(estimates)

    def drive(seconds, ramp_from):
        # Publish the true temperature at ~20 Hz while the processes run (the probe is the
        # trajectory: hold at START_K, then the ramp from lab... wall time ramp_from).
        clock = ros_probe.node.get_clock()
        start = clock.now().nanoseconds * 1e-9
        while clock.now().nanoseconds * 1e-9 - start < seconds:
            now = clock.now().nanoseconds * 1e-9
            value = START_K + (0.0 if ramp_from is None
                               else RAMP_K_PER_S * max(0.0, now - ramp_from))
            setter.publish(Temperature(temperature=value - ZERO_C))
            ros_probe.executor.spin_once(timeout_sec=0.05)
        return clock.now().nanoseconds * 1e-9

    ros_probe.wait_for_subscribers(setter)
    ramp_from = drive(HOLD_S, None)
    hold_end = len(estimates)
    drive(RAMP_S, ramp_from)
    ros_probe.spin_until(lambda: len(truth) > 0, what='true temperatures')
    real = Truth(truth.messages)
    assert max(real.values) > T_C_K + 0.2            # the ramp crossed T_c

    def error(e):
        return abs(e.mean_k - real.at(_stamp(e))), e.credible_high_k - e.credible_low_k

    hold = estimates.messages[localised:hold_end]
    assert len(hold) >= 10
    covered = [e.credible_low_k <= real.at(_stamp(e)) <= e.credible_high_k for e in hold]
    assert sum(covered) >= 0.8 * len(covered)
    # Unimodal and well inside one fringe of the target (the drift keeps the steady interval
    # at ~4 (2 D / I)^(1/4), ~0.07 K).
    assert hold[-1].modes == 1
    assert hold[-1].credible_high_k - hold[-1].credible_low_k < 0.75 * (high - low)
    ramp = estimates.messages[hold_end:]
    assert len(ramp) >= 100
    worst = max(err / width for err, width in map(error, ramp))
    assert worst <= 3.0, worst
    # Tracked all the way: the programs after the hand-over are the d = 10 target, retuned.
    after = [p for p in programs.messages if p.program_id.startswith('retune/')]
    assert len(after) >= 20
    assert {(p.protocol, p.depth) for p in after} == {('qsp', 10)}
    assert abs(after[-1].operating_temperature_k - max(real.values)) < 0.05
    for process in (backend, estimator, sequencer):
        assert process.returncode is None


def _set(ros_probe, name, value):
    request = SetParameters.Request(parameters=[Parameter(name, value=value)
                                                .to_parameter_msg()])
    return ros_probe.call(SetParameters, '/nv/nv_sequencer/set_parameters',
                          request).results[0]


def test_parameters_are_set_like_ros2_param_set(ros_processes, ros_probe):
    programs = ros_probe.subscribe(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'protocol:=ramsey',
                                    '-p', 'closed_loop:=false')
    sequencer.wait_for_log('published target/0')
    ros_probe.wait_for_messages(programs, 1)
    # A valid change: a new program with a new id and the new shots.
    result = _set(ros_probe, 'shots', 20000)
    assert result.successful, result.reason
    ros_probe.spin_until(lambda: len(programs) >= 2, what='the program after the change')
    assert (programs.messages[1].program_id, programs.messages[1].shots) == ('target/1', 20000)
    # Out of range (the descriptor) and invalid (the library): refused, nothing published.
    result = _set(ros_probe, 'depth', 0)
    assert not result.successful and 'depth' in result.reason
    result = _set(ros_probe, 'optical_duty_max', 0.1)       # the program's duty is 0.68
    assert not result.successful and result.reason.startswith('optical_duty: ')
    result = _set(ros_probe, 'protocol', 'bogus')
    assert not result.successful and "expected one of ['auto'" in result.reason
    ros_probe.spin_for(0.5)
    assert len(programs) == 2
    assert sequencer.returncode is None


def test_a_silent_estimator_is_reported_and_the_program_kept(ros_processes, ros_probe):
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics')
    programs = ros_probe.subscribe(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
    ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'protocol:=ramsey',
                        '-p', 'silence_timeout_s:=0.5', '-p', 'period_s:=0.2')

    def silent():
        return [d.status[0] for d in diagnostics.messages
                if d.status[0].name == '/nv/nv_sequencer'
                and d.status[0].level == DiagnosticStatus.WARN
                and 'estimator silent' in d.status[0].message]

    ros_probe.spin_until(lambda: bool(silent()) and len(programs) >= 1,
                         what='the silence on /diagnostics and the program')
    assert 'the last program keeps running' in silent()[0].message
    ros_probe.spin_for(0.5)
    assert len(programs) == 1 and programs.messages[0].program_id == 'stage0/0'


@pytest.mark.parametrize('protocol, depth', [('spin_echo', 2), ('cpmg', 4)])
def test_comparison_protocols_are_published(protocol, depth, ros_processes, ros_probe):
    programs = ros_probe.subscribe(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
    ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', f'protocol:={protocol}',
                        '-p', f'depth:={depth}', '-p', 'closed_loop:=false')
    ros_probe.wait_for_messages(programs, 1)
    assert (programs.messages[0].protocol, programs.messages[0].depth) == (protocol, depth)


def test_ladder_stages_are_stretched_to_the_duty_ceiling(ros_context):
    # The first stage (tau 13 ns) has the target's 2.3 us of laser time in a 2.4 us cycle:
    # above a 0.5 optical-duty ceiling the sequencer stretches its idle time instead of
    # publishing a program the backend would reject.
    from nv_core.simulation import optical_duty
    from nv_sequencer.sequencer_node import SequencerNode

    overrides = [Parameter('protocol', value='qsp'), Parameter('depth', value=3),
                 Parameter('optical_duty_max', value=0.5)]
    node = SequencerNode(context=ros_context, parameter_overrides=overrides)
    try:
        program_id, program = node._current
        assert program_id == 'stage0/0'
        assert program.t_dose_s > 0.0
        assert optical_duty(program) <= 0.5
    finally:
        node.destroy_node()
