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

"""QoS profiles in rosbag2's YAML spelling, and the MCAP channel metadata that holds them."""

from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

from nv_recording.bag.constants import INFINITE_DURATION
import yaml


def duration_dict(nanoseconds: Optional[int]) -> Dict[str, int]:
    """Return a QoS duration ``{'sec', 'nsec'}``; ``None`` means infinite."""
    if nanoseconds is None:
        return dict(INFINITE_DURATION)
    return {'sec': int(nanoseconds) // 10 ** 9, 'nsec': int(nanoseconds) % 10 ** 9}


def qos_dict(*, history: str = 'keep_last', depth: int = 10, reliability: str = 'reliable',
             durability: str = 'volatile', deadline: Optional[Mapping[str, int]] = None,
             lifespan: Optional[Mapping[str, int]] = None, liveliness: str = 'automatic',
             liveliness_lease_duration: Optional[Mapping[str, int]] = None,
             avoid_ros_namespace_conventions: bool = False) -> Dict[str, Any]:
    """
    Return one offered QoS profile in rosbag2's version-9 form (policy names as strings).

    Durations are ``{'sec', 'nsec'}`` dicts, infinite (:data:`INFINITE_DURATION`) if omitted.
    """
    return {
        'history': history, 'depth': int(depth), 'reliability': reliability,
        'durability': durability,
        'deadline': dict(deadline or INFINITE_DURATION),
        'lifespan': dict(lifespan or INFINITE_DURATION),
        'liveliness': liveliness,
        'liveliness_lease_duration': dict(liveliness_lease_duration or INFINITE_DURATION),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def dump_qos_profiles(profiles: Sequence[Mapping[str, Any]]) -> str:
    """Return the YAML text of a list of QoS profiles (the channel metadata's value)."""
    if not profiles:
        return ''
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False,
                          default_flow_style=False)


def load_qos_profiles(text: Union[str, Sequence[Mapping[str, Any]], None]) -> List[Dict]:
    """Return the QoS profiles of a channel's ``offered_qos_profiles`` (YAML text or list)."""
    if not text:
        return []
    if isinstance(text, str):
        loaded = yaml.safe_load(text)
        return [dict(p) for p in loaded or []]
    return [dict(p) for p in text]


def channel_metadata(qos_profiles: Sequence[Mapping[str, Any]],
                     type_hash: str) -> Dict[str, str]:
    """Return the MCAP channel metadata rosbag2 writes: ``offered_qos_profiles``, hash."""
    return {'offered_qos_profiles': dump_qos_profiles(qos_profiles),
            'topic_type_hash': type_hash}
