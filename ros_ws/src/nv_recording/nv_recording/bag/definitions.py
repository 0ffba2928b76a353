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
Message definitions and type hashes, from the ``.msg`` and ``.json`` files of the packages.

The ``.msg`` files are found under ``<prefix>/share/<pkg>/msg/`` of ``AMENT_PREFIX_PATH`` and
of the running Python's prefix (:func:`share_dirs`).
"""

import json
import os
from pathlib import Path
import re
import sys
from typing import Iterable, List, Optional

from nv_recording.bag.constants import BagError, DEFINITION_DELIMITER, PathLike

# Field types of .msg files that are not messages (rosbag2_cpp's PRIMITIVE_TYPES, + wstring).
_PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))
# rosbag2_cpp's MSG_FIELD_TYPE_REGEX: the type of a field, at the start of a line.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_TYPE_NAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$')


def share_dirs(search_paths: Optional[Iterable[PathLike]] = None) -> List[Path]:
    """
    Return the ``share`` directories searched for message definitions, in order.

    ``search_paths`` (prefixes) replaces the default: the entries of ``AMENT_PREFIX_PATH``,
    then ``$VIRTUAL_ENV`` and the running Python's prefix (where the ROS wheels install).
    """
    if search_paths is None:
        prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
        prefixes += [p for p in (os.environ.get('VIRTUAL_ENV'), sys.prefix) if p]
    else:
        prefixes = [os.fspath(p) for p in search_paths]
    seen: List[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / 'share'
        if share not in seen:
            seen.append(share)
    return seen


def split_type_name(type_name: str) -> tuple:
    """Return ``(package, name)`` of ``pkg/msg/Type`` or ``pkg/Type``; raise BagError."""
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise BagError(f'type name {type_name!r}: expected pkg/msg/Type or pkg/Type')
    return match.group(1), match.group(2)


def normalise_type_name(type_name: str) -> str:
    """Return ``pkg/msg/Type`` for ``pkg/Type`` or ``pkg/msg/Type``."""
    package, name = split_type_name(type_name)
    return f'{package}/msg/{name}'


def definition_file(type_name: str, suffix: str = '.msg',
                    search_paths: Optional[Iterable[PathLike]] = None) -> Path:
    """Return the path of ``share/<pkg>/msg/<Type><suffix>``; raise BagError if not found."""
    package, name = split_type_name(type_name)
    for share in share_dirs(search_paths):
        path = share / package / 'msg' / f'{name}{suffix}'
        if path.is_file():
            return path
    raise BagError(f'type {type_name}: no msg/{name}{suffix} in the share directory of '
                   f'{package} (searched {", ".join(map(str, share_dirs(search_paths)))})')


def msg_dependencies(text: str, package: str) -> List[str]:
    """Return the message types a ``.msg`` text uses, sorted, as ``pkg/Type``."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVE_TYPES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


def message_definition(type_name: str,
                       search_paths: Optional[Iterable[PathLike]] = None) -> str:
    """
    Return the ``ros2msg`` schema text of ``type_name`` with all its dependencies.

    The type's ``.msg`` text then, depth first and each once, every dependency as a line of
    80 ``=``, ``MSG: pkg/Type`` and its text (rosbag2_cpp's ``get_full_text``).
    """
    seen = set()

    def full_text(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'type {type_name}: dependencies nested too deep')
        package, _ = split_type_name(name)
        text = definition_file(name, '.msg', search_paths).read_text()
        for dependency in msg_dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                text += f'\n{DEFINITION_DELIMITER}\nMSG: {dependency}\n'
                text += full_text(dependency, depth - 1)
        return text

    return full_text(type_name, 50)


def type_description_hash(type_name: str,
                          search_paths: Optional[Iterable[PathLike]] = None) -> str:
    """Return the ``RIHS01_...`` hash of ``type_name`` from its ``.json``, '' if none."""
    wanted = normalise_type_name(type_name)
    try:
        description = json.loads(definition_file(type_name, '.json', search_paths).read_text())
    except (BagError, ValueError):
        return ''
    for entry in description.get('type_hashes', ()):
        if entry.get('type_name') == wanted:
            return str(entry.get('hash_string', ''))
    return ''
