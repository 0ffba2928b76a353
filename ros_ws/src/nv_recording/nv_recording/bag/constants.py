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

"""The constants of the rosbag2 layout, and the path type and error the bag helpers share."""

import os
from typing import Union

#: Version of rosbag2's ``metadata.yaml`` written here (ROS 2 Jazzy).
BAG_VERSION = 9
#: The ROS distribution written into ``metadata.yaml``.
ROS_DISTRO = 'jazzy'
#: Name of the bag's metadata file.
METADATA_FILE = 'metadata.yaml'
#: Top-level key of ``metadata.yaml``.
METADATA_KEY = 'rosbag2_bagfile_information'
#: Storage identifier of an MCAP bag.
STORAGE_IDENTIFIER = 'mcap'
#: MCAP profile of ROS 2 recordings.
PROFILE = 'ros2'
#: Schema encoding of ROS 2 ``.msg`` definitions.
SCHEMA_ENCODING = 'ros2msg'
#: Message encoding (serialization format) of ROS 2 messages.
MESSAGE_ENCODING = 'cdr'
#: Name of the MCAP metadata record of the suite's run metadata.
RUN_METADATA_NAME = 'nv_run'
#: Name of rosbag2's own MCAP metadata record (key ``serialized_metadata``).
ROSBAG2_METADATA_NAME = 'rosbag2'
#: The line between two definitions of a ``ros2msg`` schema.
DEFINITION_DELIMITER = '=' * 80
#: Default chunk size of the MCAP files [bytes].
DEFAULT_CHUNK_SIZE = 1024 * 1024
#: rosbag2's spelling of an infinite QoS duration (``RMW_DURATION_INFINITE``).
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}
#: A QoS duration left to the middleware's default.
UNSPECIFIED_DURATION = {'sec': 0, 'nsec': 0}
#: The suffix of an unfinished MCAP file kept by :func:`repair`.
UNFINISHED_SUFFIX = '.unfinished'

PathLike = Union[str, 'os.PathLike[str]']


class BagError(ValueError):
    """A bag directory or one of its files cannot be read or written as asked."""
