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
The executor a node runs in (``nv_bridge.node_runtime.make_executor``, ``NV_EXECUTOR``).

rclpy's events executor by default, its single-threaded executor on request; an unknown value
is one line and exit code 2. Both run the nodes: a backend and an estimator in the fallback
answer a program and publish estimates, and stop cleanly on SIGINT and SIGTERM. (Every other
ROS test runs the nodes in the default, the events executor.) The recorder's count of lost
messages is polled, without the event callback that can deadlock in that executor.
"""

import signal
import subprocess
import sys
import time

from nv_bridge.node_runtime import executor_choice, EXECUTOR_VARIABLE, make_executor
from nv_bridge.publisher_gid import GidSubscription
from nv_bridge.qos import PROGRAM_QOS, RESULTS_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core.analysis import optimize_readout_phase
from nv_core.programs import ramsey
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_msgs_py.msg import TemperatureEstimate
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Empty

TRUST_PROBE = ('-p', 'program_sources:=[/nv_test_probe]')


def test_the_choice_defaults_to_the_events_executor(monkeypatch, ros_context):
    monkeypatch.delenv(EXECUTOR_VARIABLE, raising=False)
    assert executor_choice() == 'events'
    assert type(make_executor(context=ros_context)).__name__ == 'EventsExecutor'
    monkeypatch.setenv(EXECUTOR_VARIABLE, 'single_threaded')
    assert executor_choice() == 'single_threaded'
    assert isinstance(make_executor(context=ros_context), SingleThreadedExecutor)
    assert type(make_executor('events', ros_context)).__name__ == 'EventsExecutor'
    monkeypatch.setenv(EXECUTOR_VARIABLE, 'multi')
    with pytest.raises(ValueError, match="NV_EXECUTOR='multi' is not one of events, "
                                         'single_threaded'):
        executor_choice()


def test_an_unknown_executor_is_one_line_and_exit_2(ros_processes):
    node = ros_processes.start('nv_estimator', 'nv-estimator', env={EXECUTOR_VARIABLE: 'x'})
    assert node.popen.wait(timeout=60) == 2, node.log()
    lines = [line for line in node.log().splitlines() if line.strip()]
    assert lines == ["nv-estimator: NV_EXECUTOR='x' is not one of events, single_threaded"]


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM])
def test_the_single_threaded_fallback_runs_the_nodes(stop_signal, ros_processes, ros_probe):
    env = {EXECUTOR_VARIABLE: 'single_threaded'}
    estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
    estimator = ros_processes.start('nv_estimator', 'nv-estimator', env=env)
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend', *TRUST_PROBE,
                                  '-p', 'time_scale:=1.0', env=env)
    estimator.wait_for_log('estimator started')
    backend.wait_for_log('sim_backend started')
    program = optimize_readout_phase(ramsey(1e-7, 0.0, shots=1000)).program
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    ros_probe.wait_for_subscribers(publisher)
    publisher.publish(program_to_msg(program, program_id='probe/fallback'))
    ros_probe.spin_until(lambda: len(estimates.messages) >= 20, timeout=30.0,
                         what='20 estimates')
    assert estimates.messages[-1].shots_used > estimates.messages[0].shots_used
    assert backend.stop(stop_signal) == 0
    assert estimator.stop(stop_signal) == 0
    for node in (backend, estimator):
        assert 'shutting down' in node.log() and 'releasing ROS resources' in node.log()


#: A process that publishes bursts of 5000 empty messages, best effort, as fast as it can,
#: every 0.3 s once matched, for at most 30 s.
FLOOD = """
import time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Empty
rclpy.init()
node = rclpy.create_node('nv_test_flood')
publisher = node.create_publisher(Empty, '/nv_test_lost', QoSProfile(
    depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
while publisher.get_subscription_count() < 1:
    time.sleep(0.01)
end = time.monotonic() + 30.0
while time.monotonic() < end:
    for _ in range(5000):
        publisher.publish(Empty())
    time.sleep(0.3)
"""


def test_lost_messages_are_polled_without_an_event_callback(ros_domain, ros_context):
    # The recorder's count of lost messages (GidSubscription.take_lost): read from the
    # middleware when asked, no event callback (which can deadlock in the events executor).
    # A best-effort flood that nobody takes from loses messages in some bursts (sequence
    # gaps the reader sees), not in every one (measured: about half): polled until a loss.
    node = rclpy.create_node('nv_test_lost', context=ros_context)
    flood = None
    try:
        subscription = GidSubscription(node, Empty, '/nv_test_lost', None, QoSProfile(
            depth=5, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True, track_lost=True)
        assert subscription.take_lost() == 0
        flood = subprocess.Popen([sys.executable, '-c', FLOOD], env=ros_domain.env)
        lost, deadline = 0, time.monotonic() + 40.0
        while lost == 0 and time.monotonic() < deadline and flood.poll() is None:
            time.sleep(0.2)
            while subscription.take() is not None:
                pass
            lost = subscription.take_lost()
        assert lost > 0, 'no message lost in the flood (or the middleware did not count it)'
        flood.kill()
        flood.wait(timeout=10)
        time.sleep(0.2)
        subscription.take_lost()
        assert subscription.take_lost() == 0          # counted once: nothing new since
        subscription.destroy(node)
    finally:
        if flood is not None and flood.poll() is None:
            flood.kill()
        node.destroy_node()
