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
Several sensors on one DDS domain: k = 4 independent stacks, no cross-talk.

The supervisor (the class ``nv-suite`` runs, in this process) starts four stacks in the
namespaces nv0 ... nv3, one recorder per sensor, the other three nodes of a sensor in one
container (composed, ``nv-suite``'s default). Each sensor's true temperature is set per
namespace: for nv0 ... nv2 by keys ``/nv<i>/nv_sim_backend`` of an extra parameter file (the
ROS way), for nv3 by ``nv3/sim_backend`` overrides (``-p``, which win over the file's decoy).
Each estimator must converge to ITS sensor's temperature (they are 1 K apart, each estimate
much narrower), every topic of a namespace must be fed and read only by that namespace's
nodes, and each bag must hold its own sensor's topics and no other's.
"""

from pathlib import Path

from mcap_read import topic_counts
from nv_bridge.qos import RESULTS_QOS
from nv_bringup import suite
from nv_bringup.supervisor import suite_commands, Supervisor
from nv_msgs_py.msg import TemperatureEstimate
import yaml


#: True temperature of each sensor [K]; nv3's comes from an override of a decoy in the file.
TRUE_K = {'nv0': 303.5, 'nv1': 304.5, 'nv2': 305.5, 'nv3': 306.5}
DECOY_K = 300.0
#: Converged: the estimate within this of the truth [K], its credible interval narrower
#: than the spacing of the sensors.
TOLERANCE_K, WIDTH_K = 0.3, 0.8
TIMEOUT_S = 90.0
NAMESPACE_TOPICS = ('program', 'counts', 'estimate', 'fisher', 'sim/true_temperature')


def _extra_params(path: Path) -> Path:
    sections = {f'/{ns}/nv_sim_backend': {'ros__parameters': {
        'true_temperature_k': DECOY_K if ns == 'nv3' else value, 'seed': 11 + i}}
        for i, (ns, value) in enumerate(TRUE_K.items())}
    path.write_text(yaml.safe_dump(sections))
    return path


def _converged(estimate, true_k: float) -> bool:
    return (estimate.modes == 1 and abs(estimate.mean_k - true_k) < TOLERANCE_K
            and estimate.credible_low_k <= true_k <= estimate.credible_high_k
            and estimate.credible_high_k - estimate.credible_low_k < WIDTH_K)


def _describe(estimate) -> str:
    return (f'{estimate.mean_k:.3f} K [{estimate.credible_low_k:.3f}, '
            f'{estimate.credible_high_k:.3f}], {estimate.modes} mode(s), '
            f'{estimate.shots_used} shots')


def test_four_sensors_on_one_domain(ros_domain, ros_probe, tmp_path):
    record = tmp_path / 'rec'
    commands = suite_commands(
        list(TRUE_K), record, [_extra_params(tmp_path / 'sensors.yaml')],
        {'sim_backend': {'time_scale': 50.0}, 'sequencer': {'shots': 10000},
         'nv3/sim_backend': {'true_temperature_k': TRUE_K['nv3']}}, compose=True)
    # As nv-suite starts them: per sensor its recorder and one container of the other three.
    assert len(commands) == 8
    inboxes = {ns: ros_probe.subscribe(TemperatureEstimate, f'/{ns}/estimate', RESULTS_QOS)
               for ns in TRUE_K}
    lines = []
    supervisor = Supervisor(commands, env=ros_domain.env, grace_s=15.0,
                            echo=lambda prefix, line: lines.append((prefix, line)))
    with supervisor:
        def until(condition):
            def check():
                supervisor.poll(0.0)             # relay the output, notice deaths
                assert not supervisor.deaths, supervisor.deaths
                return condition()
            return check

        def all_converged():
            return all(inbox.messages and _converged(inbox.messages[-1], TRUE_K[ns])
                       for ns, inbox in inboxes.items())

        try:
            ros_probe.spin_until(until(all_converged), timeout=TIMEOUT_S,
                                 what='every estimator converged to its own sensor')
        except AssertionError as error:
            last = {ns: _describe(inbox.messages[-1]) if inbox.messages else None
                    for ns, inbox in inboxes.items()}
            raise AssertionError(f'{error}; last estimates: {last}') from None
        # No cross-talk: each namespace's topics are published and read by its own nodes.
        node = ros_probe.node
        for ns in TRUE_K:
            for topic in NAMESPACE_TOPICS:
                name = f'/{ns}/{topic}'
                publishers = node.get_publishers_info_by_topic(name)
                assert [p.node_namespace for p in publishers] == [f'/{ns}'], (name, publishers)
            readers = node.get_subscriptions_info_by_topic(f'/{ns}/counts')
            # (The sequencer looks at the newest batch: which program runs.)
            assert sorted(r.node_name for r in readers) == ['nv_estimator', 'nv_recorder',
                                                            'nv_sequencer']
            assert {r.node_namespace for r in readers} == {f'/{ns}'}
        # Each recorder has subscribed to its estimates (it discovers topics every 0.5 s) and
        # more estimates came since: they are in the bags.
        ros_probe.spin_until(until(lambda: all(
            'nv_recorder' in [r.node_name for r in node.get_subscriptions_info_by_topic(
                f'/{ns}/estimate')] for ns in TRUE_K)), timeout=TIMEOUT_S,
            what='every recorder subscribed to its estimates')
        seen = {ns: len(inbox) for ns, inbox in inboxes.items()}
        ros_probe.spin_until(until(lambda: all(len(inbox) >= seen[ns] + 2
                                               for ns, inbox in inboxes.items())),
                             timeout=TIMEOUT_S, what='estimates after the recorders subscribed')
        assert supervisor.stop() == 0, supervisor.summary()
    for ns in TRUE_K:
        prefixes = {prefix for prefix, _ in lines if prefix.startswith(f'{ns}/')}
        assert prefixes == {suite.command_key(ns, 'recorder'),
                            f'{ns}/sequencer+sim_backend+estimator'}
        topics = topic_counts(suite.bag_directory(record, ns))
        assert topics[f'/{ns}/estimate'] >= 1 and topics[f'/{ns}/counts'] >= 1
        assert {t for t in topics if t != '/diagnostics'} <= {
            f'/{ns}/{t}' for t in NAMESPACE_TOPICS + ('temperature', 'program_status')}
