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
The suite's Fast DDS discovery profile (``nv_bridge.discovery``), without ROS.

It is set only where the environment has no profile of its own and runs Fast DDS; the file
is installed with the package and is a Fast DDS participant profile announcing every 0.1 s.
(That it makes short-lived publishers recorded is tested through real processes in
``tests/ros/test_recording_complete.py``.)
"""

import xml.etree.ElementTree as ElementTree

from nv_bridge import discovery
import pytest

NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def test_the_profile_is_set_in_a_plain_environment():
    env = {}
    assert discovery.use_fast_discovery(env) == str(discovery.PROFILE)
    assert env == {'FASTRTPS_DEFAULT_PROFILES_FILE': str(discovery.PROFILE)}
    env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}
    assert discovery.use_fast_discovery(env) == str(discovery.PROFILE)


@pytest.mark.parametrize('env', [
    {'FASTRTPS_DEFAULT_PROFILES_FILE': '/lab/own.xml'},
    {'FASTDDS_DEFAULT_PROFILES_FILE': '/lab/own.xml'},
    {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'},
])
def test_the_users_profile_or_another_rmw_is_left_alone(env):
    before = dict(env)
    assert discovery.use_fast_discovery(env) is None
    assert env == before


def test_the_installed_profile_announces_every_tenth_of_a_second():
    root = ElementTree.parse(discovery.PROFILE).getroot()
    participants = root.findall(f'{NS}participant')
    assert len(participants) == 1 and participants[0].get('is_default_profile') == 'true'
    lease = participants[0].find(f'{NS}rtps/{NS}builtin/{NS}discovery_config/'
                                 f'{NS}leaseAnnouncement')
    period = int(lease.find(f'{NS}sec').text) + int(lease.find(f'{NS}nanosec').text) * 1e-9
    assert period == pytest.approx(discovery.ANNOUNCEMENT_PERIOD_S)
    # Nothing else of Fast DDS's defaults is changed.
    config = participants[0].find(f'{NS}rtps/{NS}builtin/{NS}discovery_config')
    assert [child.tag for child in config] == [f'{NS}leaseAnnouncement']
