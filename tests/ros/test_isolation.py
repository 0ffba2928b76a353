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
Isolation of ROS tests: a test's domain sees none of another test's traffic.

Two sequencers publish on the same topic (/nv/program) in two leased domains, with different
tau_s; each domain's probe receives only its own sequencer's programs, and a probe of a third
domain sees neither node nor message. The same holds between tests running in parallel
(pytest-xdist workers), since every test leases its own domain.
"""

import os

from nv_bridge.qos import PROGRAM_QOS
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
import pytest

#: A sequencer publishing one fixed Ramsey program (its tau tells the domains apart).
RAMSEY = ('-p', 'protocol:=ramsey', '-p', 'closed_loop:=false')


def test_two_domains_do_not_see_each_other(ros_processes, ros_domain_factory,
                                           ros_probe_factory):
    domain_a, domain_b, domain_c = (ros_domain_factory() for _ in range(3))
    assert len({domain_a.domain_id, domain_b.domain_id, domain_c.domain_id}) == 3
    probes = {name: ros_probe_factory(domain) for name, domain in
              (('a', domain_a), ('b', domain_b), ('c', domain_c))}
    inboxes = {name: probe.subscribe(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
               for name, probe in probes.items()}
    ros_processes.start('nv_sequencer', 'nv-sequencer', *RAMSEY, '-p', 'tau_s:=1e-6',
                        domain=domain_a, name='sequencer-a')
    ros_processes.start('nv_sequencer', 'nv-sequencer', *RAMSEY, '-p', 'tau_s:=2e-6',
                        domain=domain_b, name='sequencer-b')
    for name in ('a', 'b'):
        probes[name].wait_for_messages(inboxes[name], 1, what=f'the program in domain {name}')
    probes['c'].spin_for(0.5)
    assert {m.tau_s for m in inboxes['a'].messages} == {1e-6}
    assert {m.tau_s for m in inboxes['b'].messages} == {2e-6}
    assert not inboxes['c'].messages
    assert '/nv/nv_sequencer' in probes['a'].node_names()
    assert '/nv/nv_sequencer' not in probes['c'].node_names()


@pytest.mark.parametrize('worker_task', range(4))
def test_parallel_tests_on_the_same_topic(worker_task, ros_processes, ros_probe):
    """Run in parallel with -n 2: each instance must see only its own programs."""
    tau_s = (worker_task + 1) * 1e-7 + os.getpid() % 1000 * 1e-10
    inbox = ros_probe.subscribe(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    ros_processes.start('nv_sequencer', 'nv-sequencer', *RAMSEY, '-p', f'tau_s:={tau_s!r}')
    ros_probe.wait_for_messages(inbox, 1, what='the program')
    ros_probe.spin_for(0.3)
    assert {m.tau_s for m in inbox.messages} == {tau_s}
