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

"""The bag directory: its split MCAP files and its ``metadata.yaml``."""

import json
import os
from pathlib import Path
import re
from typing import Any, Dict, List, Mapping, Optional, Sequence

from nv_recording.bag.constants import BAG_VERSION, BagError, MESSAGE_ENCODING, \
    METADATA_FILE, METADATA_KEY, PathLike, ROS_DISTRO, STORAGE_IDENTIFIER
from nv_recording.bag.qos import load_qos_profiles
import yaml

_SPLIT_INDEX = re.compile(r'_(\d+)\.mcap$')


def bag_name(bag_dir: PathLike) -> str:
    """Return the bag's name: its directory's name."""
    return Path(bag_dir).resolve().name


def split_file_name(bag_dir: PathLike, index: int) -> str:
    """Return the file name of split ``index``: ``<name>_<index>.mcap``."""
    return f'{bag_name(bag_dir)}_{int(index)}.mcap'


def _split_index(path: Path) -> int:
    match = _SPLIT_INDEX.search(path.name)
    return int(match.group(1)) if match else -1


def mcap_paths(bag_dir: PathLike) -> List[Path]:
    """
    Return the bag's MCAP files in split order.

    From ``metadata.yaml``'s ``relative_file_paths`` when it exists, else the directory's
    ``*.mcap`` files sorted by their ``_<index>`` suffix. Raises BagError if there is none.
    """
    bag_dir = Path(bag_dir)
    if (bag_dir / METADATA_FILE).is_file():
        paths = [bag_dir / p for p in read_metadata(bag_dir).get('relative_file_paths') or ()]
    else:
        paths = sorted(bag_dir.glob('*.mcap'), key=lambda p: (_split_index(p), p.name))
    if not paths:
        raise BagError(f'{bag_dir}: no MCAP file in the bag directory')
    return paths


def mcap_path(bag_dir: PathLike) -> Path:
    """Return the path of the bag's first MCAP file (``<name>_0.mcap``)."""
    return mcap_paths(bag_dir)[0]


def read_metadata(bag_dir: PathLike) -> Dict[str, Any]:
    """Return the parsed ``metadata.yaml``'s ``rosbag2_bagfile_information``."""
    path = Path(bag_dir) / METADATA_FILE
    try:
        loaded = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise BagError(f'{path}: cannot read the bag metadata: {error}') from None
    if not isinstance(loaded, dict) or not isinstance(loaded.get(METADATA_KEY), dict):
        raise BagError(f'{path}: expected a mapping under {METADATA_KEY!r}')
    return loaded[METADATA_KEY]


def custom_data_strings(custom_data: Optional[Mapping[str, Any]]) -> Dict[str, str]:
    """Return ``custom_data`` as strings: a string stays, anything else becomes JSON text."""
    return {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True, default=str)
            for k, v in (custom_data or {}).items()}


def metadata_dict(files: Sequence[Mapping[str, Any]], topics: Sequence[Mapping[str, Any]],
                  starting_time_ns: int, duration_ns: int,
                  custom_data: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """
    Return rosbag2's ``BagMetadata`` (version 9) as a dict.

    ``files``: one dict per MCAP file, in split order, with ``path`` (relative to the bag
    directory), ``starting_time_ns``, ``duration_ns``, ``message_count``. ``topics``: one
    dict per topic with ``name``, ``type`` (``pkg/msg/Type``), ``message_count``, and
    optionally ``offered_qos_profiles`` (a list of :func:`qos_dict` or their YAML text),
    ``type_description_hash`` and ``serialization_format`` (default ``cdr``).
    """
    topic_entries = []
    for topic in topics:
        topic_entries.append({
            'topic_metadata': {
                'name': str(topic['name']),
                'type': str(topic['type']),
                'serialization_format': str(topic.get('serialization_format',
                                                      MESSAGE_ENCODING)),
                'offered_qos_profiles': load_qos_profiles(topic.get('offered_qos_profiles')),
                'type_description_hash': str(topic.get('type_description_hash', '')),
            },
            'message_count': int(topic['message_count']),
        })
    file_entries = [{
        'path': str(f['path']),
        'starting_time': {'nanoseconds_since_epoch': int(f['starting_time_ns'])},
        'duration': {'nanoseconds': int(f['duration_ns'])},
        'message_count': int(f['message_count']),
    } for f in files]
    return {
        'version': BAG_VERSION,
        'storage_identifier': STORAGE_IDENTIFIER,
        'duration': {'nanoseconds': int(duration_ns)},
        'starting_time': {'nanoseconds_since_epoch': int(starting_time_ns)},
        'message_count': sum(int(t['message_count']) for t in topics),
        'topics_with_message_count': topic_entries,
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [str(f['path']) for f in files],
        'files': file_entries,
        'custom_data': custom_data_strings(custom_data),
        'ros_distro': ROS_DISTRO,
    }


def dump_metadata(metadata: Mapping[str, Any]) -> str:
    """Return the text of a ``metadata.yaml`` holding ``metadata`` (a :func:`metadata_dict`)."""
    return yaml.safe_dump({METADATA_KEY: dict(metadata)}, sort_keys=False,
                          default_flow_style=False, allow_unicode=True)


def write_metadata(bag_dir: PathLike, files: Sequence[Mapping[str, Any]],
                   topics: Sequence[Mapping[str, Any]], starting_time_ns: int,
                   duration_ns: int, custom_data: Optional[Mapping[str, Any]] = None) -> Path:
    """
    Write the bag's ``metadata.yaml`` (arguments of :func:`metadata_dict`); return its path.

    Written to a temporary file and renamed, so a reader never sees half a file.
    """
    path = Path(bag_dir) / METADATA_FILE
    text = dump_metadata(metadata_dict(files, topics, starting_time_ns, duration_ns,
                                       custom_data))
    temporary = path.with_name(METADATA_FILE + '.tmp')
    temporary.write_text(text)
    os.replace(temporary, path)
    return path
