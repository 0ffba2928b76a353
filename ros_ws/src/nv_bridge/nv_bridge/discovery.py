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
Fast discovery for the nodes that must catch short-lived publishers (recorder, backends).

Fast DDS's participants announce themselves every 3 s after their first few announcements.
With the suite's localhost discovery (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: unicast
to the local ports, no multicast) a new participant learns of an existing one only at that
one's next periodic announcement, so a publisher that lives one second (``ros2 topic pub
--once``, a script) was matched by the recorder in about half of the cases, and what it
published was not recorded (measured: ``bench/bench_one_shot.py``, bench/README.md (m2):
match latencies spread uniformly over 0-3 s). The recorder and the backends therefore load
:data:`PROFILE`, a participant profile that announces every 0.1 s (everything else Fast
DDS's default; ~0.5 % of a core per node), unless the user has a profile of their own
(:data:`PROFILE_VARIABLES` set: theirs is used unchanged) or another RMW than Fast DDS runs.
"""

import os
from pathlib import Path
from typing import MutableMapping, Optional

#: The suite's participant profile (package data of nv_bridge).
PROFILE = Path(__file__).with_name('fastdds_discovery.xml')
#: The environment variables Fast DDS reads its default profile file from.
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
#: Period of the profile's announcements [s].
ANNOUNCEMENT_PERIOD_S = 0.1


def use_fast_discovery(environ: Optional[MutableMapping[str, str]] = None) -> Optional[str]:
    """
    Point Fast DDS at :data:`PROFILE` in ``environ`` (default ``os.environ``), before rclpy.init.

    Returns the profile's path when it was set, or None when the environment keeps its own
    (a profile file of the user's, or ``RMW_IMPLEMENTATION`` other than Fast DDS).
    """
    environ = os.environ if environ is None else environ
    if any(environ.get(name) for name in PROFILE_VARIABLES):
        return None
    if not environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp').startswith('rmw_fastrtps'):
        return None
    environ[PROFILE_VARIABLES[0]] = str(PROFILE)
    return str(PROFILE)
