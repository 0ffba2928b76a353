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
Recordings in the rosbag2 layout, without ROS: schemas, channels, ``metadata.yaml``, repair.

A *bag* is a directory ``<name>/`` holding ``metadata.yaml`` (rosbag2 version
:data:`BAG_VERSION`) next to its MCAP files ``<name>_0.mcap``, ``<name>_1.mcap``, ... (one per
split). This module needs only ``mcap`` and ``yaml`` (no rclpy), so the recorder, the
ROS-free replay and the tests share it. It follows rosbag2 Jazzy (``rosbag2_storage_mcap``,
``rosbag2_storage``'s YAML and ``rosbag2_cpp``'s local message definition source):

- profile ``ros2``; one schema per type, named ``pkg/msg/Type``, encoding ``ros2msg``, whose
  data is the type's ``.msg`` text followed, depth first, for each dependency (sorted, each
  once in the whole text) by a line of 80 ``=``, a line ``MSG: pkg/Type`` and its text
  (:func:`message_definition`, the ``.msg`` files found under ``<prefix>/share/<pkg>/msg/`` of
  ``AMENT_PREFIX_PATH`` and of the running Python's prefix);
- channels with message encoding ``cdr`` and the metadata ``offered_qos_profiles`` (a YAML
  list, version 9 spelling: ``keep_last``, ``reliable``, ``transient_local``, ...) and
  ``topic_type_hash`` (the ``RIHS01_...`` hash of the type's ``.json`` next to its ``.msg``):
  :func:`channel_metadata`;
- ``metadata.yaml`` with key ``rosbag2_bagfile_information`` (:func:`write_metadata`,
  :func:`read_metadata`); ``custom_data`` is a map of strings (rosbag2's type), so other
  values are stored as JSON text.

The suite adds a metadata record :data:`RUN_METADATA_NAME` (``nv_run``) to each MCAP file:
node parameters, seeds, package versions and the git commit, each value JSON text
(:func:`run_metadata`); the same keys go into ``custom_data``.

:func:`repair` rebuilds an unfinished recording (a recorder killed with SIGKILL, a full disk):
each MCAP file without its summary is read with mcap's stream reader up to its last complete
record (a chunk is complete or not read at all), and rewritten complete, with its summary and
indexes; then ``metadata.yaml`` is written from the files' summaries.

One module per part: :mod:`~nv_recording.bag.constants` (the constants, :class:`BagError`),
:mod:`~nv_recording.bag.definitions` (schemas, type hashes), :mod:`~nv_recording.bag.qos`
(QoS profiles, channel metadata), :mod:`~nv_recording.bag.layout` (split files,
``metadata.yaml``), :mod:`~nv_recording.bag.run` (run metadata) and
:mod:`~nv_recording.bag.recovery` (summaries, repair).
"""

from nv_recording.bag.constants import BAG_VERSION, BagError, DEFAULT_CHUNK_SIZE, \
    DEFINITION_DELIMITER, INFINITE_DURATION, MESSAGE_ENCODING, METADATA_FILE, METADATA_KEY, \
    PathLike, PROFILE, ROS_DISTRO, ROSBAG2_METADATA_NAME, RUN_METADATA_NAME, SCHEMA_ENCODING, \
    STORAGE_IDENTIFIER, UNFINISHED_SUFFIX, UNSPECIFIED_DURATION
from nv_recording.bag.definitions import definition_file, message_definition, \
    msg_dependencies, normalise_type_name, share_dirs, split_type_name, type_description_hash
from nv_recording.bag.layout import bag_name, custom_data_strings, dump_metadata, mcap_path, \
    mcap_paths, metadata_dict, read_metadata, split_file_name, write_metadata
from nv_recording.bag.qos import channel_metadata, dump_qos_profiles, duration_dict, \
    load_qos_profiles, qos_dict
from nv_recording.bag.recovery import bag_metadata_from_files, file_summary, is_complete, \
    read_unfinished, repair, rewrite_mcap, write_metadata_from_files
from nv_recording.bag.run import decode_run_metadata, git_commit, package_version, \
    package_versions, run_metadata

__all__ = [
    'bag_metadata_from_files', 'bag_name', 'BAG_VERSION', 'BagError', 'channel_metadata',
    'custom_data_strings', 'decode_run_metadata', 'DEFAULT_CHUNK_SIZE', 'DEFINITION_DELIMITER',
    'definition_file', 'dump_metadata', 'dump_qos_profiles', 'duration_dict', 'file_summary',
    'git_commit', 'INFINITE_DURATION', 'is_complete', 'load_qos_profiles', 'mcap_path',
    'mcap_paths', 'message_definition', 'MESSAGE_ENCODING', 'metadata_dict', 'METADATA_FILE',
    'METADATA_KEY', 'msg_dependencies', 'normalise_type_name', 'package_version',
    'package_versions', 'PathLike', 'PROFILE', 'qos_dict', 'read_metadata', 'read_unfinished',
    'repair', 'rewrite_mcap', 'ROS_DISTRO', 'ROSBAG2_METADATA_NAME', 'run_metadata',
    'RUN_METADATA_NAME', 'SCHEMA_ENCODING', 'share_dirs', 'split_file_name', 'split_type_name',
    'STORAGE_IDENTIFIER', 'type_description_hash', 'UNFINISHED_SUFFIX', 'UNSPECIFIED_DURATION',
    'write_metadata', 'write_metadata_from_files',
]
