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
"""

import importlib.metadata
import json
import os
from pathlib import Path
import re
import struct
import subprocess
import sys
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Union
import xml.etree.ElementTree as ElementTree

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
from mcap.writer import CompressionType, Writer
import yaml
import zstandard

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

# Field types of .msg files that are not messages (rosbag2_cpp's PRIMITIVE_TYPES, + wstring).
_PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))
# rosbag2_cpp's MSG_FIELD_TYPE_REGEX: the type of a field, at the start of a line.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_TYPE_NAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$')
_SPLIT_INDEX = re.compile(r'_(\d+)\.mcap$')
_MCAP_MAGIC = b'\x89MCAP0\r\n'

PathLike = Union[str, 'os.PathLike[str]']


class BagError(ValueError):
    """A bag directory or one of its files cannot be read or written as asked."""


# -- message definitions --------------------------------------------------------------------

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


# -- QoS and channel metadata ---------------------------------------------------------------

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


# -- bag layout -----------------------------------------------------------------------------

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
        paths = [bag_dir / p for p in read_metadata(bag_dir).get('relative_file_paths', ())]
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
    except (OSError, yaml.YAMLError) as error:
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


# -- run metadata ---------------------------------------------------------------------------

def package_version(package: str,
                    search_paths: Optional[Iterable[PathLike]] = None) -> str:
    """Return the version of a Python distribution or of an ament package; '' if unknown."""
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        pass
    for share in share_dirs(search_paths):
        manifest = share / package / 'package.xml'
        if manifest.is_file():
            try:
                version = ElementTree.parse(manifest).getroot().findtext('version')
            except ElementTree.ParseError:
                continue
            return (version or '').strip()
    return ''


def package_versions(packages: Iterable[str]) -> Dict[str, str]:
    """Return ``{package: version}`` of the packages whose version is known."""
    versions = {name: package_version(name) for name in packages}
    return {name: version for name, version in versions.items() if version}


def git_commit(path: Optional[PathLike] = None) -> str:
    """Return the git commit of the work tree at ``path`` (+ ``-dirty``), '' when unknown."""
    where = os.fspath(path) if path is not None else os.getcwd()
    try:
        commit = subprocess.run(['git', '-C', where, 'rev-parse', 'HEAD'], capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(['git', '-C', where, 'status', '--porcelain',
                                '--untracked-files=no'], capture_output=True, text=True,
                               timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ''
    return commit + ('-dirty' if dirty else '') if commit else ''


def run_metadata(parameters: Optional[Mapping[str, Mapping[str, Any]]] = None,
                 seeds: Optional[Mapping[str, Any]] = None,
                 versions: Optional[Mapping[str, str]] = None, commit: str = '',
                 **extra: Any) -> Dict[str, str]:
    """
    Return the suite's run metadata as an MCAP metadata record's map (strings).

    ``parameters``: ``{node: {name: value}}``; ``seeds``: ``{node or name: seed}``;
    ``versions``: ``{package: version}``; ``commit``: the git commit ('' when unknown);
    ``extra``: more keys (e.g. ``recorder``, ``started_utc``). Each value is JSON text (a
    string stays as is), so the map is also valid ``custom_data``.
    """
    data: Dict[str, Any] = {
        'parameters': dict(parameters or {}), 'seeds': dict(seeds or {}),
        'versions': dict(versions or {}), 'git_commit': commit,
    }
    data.update(extra)
    return custom_data_strings(data)


def decode_run_metadata(data: Mapping[str, str]) -> Dict[str, Any]:
    """Return the values of a :func:`run_metadata` map (JSON text parsed where it is JSON)."""
    decoded: Dict[str, Any] = {}
    for key, value in data.items():
        try:
            decoded[key] = json.loads(value)
        except ValueError:
            decoded[key] = value
    return decoded


# -- summaries and repair -------------------------------------------------------------------

def is_complete(path: PathLike) -> bool:
    """Whether an MCAP file ends with its footer and magic and its summary reads."""
    path = Path(path)
    try:
        with path.open('rb') as stream:
            if path.stat().st_size < 2 * len(_MCAP_MAGIC):
                return False
            stream.seek(-len(_MCAP_MAGIC), os.SEEK_END)
            if stream.read() != _MCAP_MAGIC:
                return False
            stream.seek(0)
            return make_reader(stream).get_summary() is not None
    except (OSError, McapError, struct.error, ValueError):
        return False


def file_summary(path: PathLike) -> Dict[str, Any]:
    """
    Return what ``metadata.yaml`` needs of one complete MCAP file.

    ``{'message_count', 'starting_time_ns', 'duration_ns', 'topics': {name: {'name', 'type',
    'serialization_format', 'offered_qos_profiles', 'type_description_hash',
    'message_count'}}, 'metadata': {record name: map}}``, from the summary section.
    """
    with Path(path).open('rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise BagError(f'{path}: no summary with statistics (unfinished? run repair)')
        stats = summary.statistics
        topics: Dict[str, Dict[str, Any]] = {}
        for channel_id, channel in sorted(summary.channels.items()):
            schema = summary.schemas.get(channel.schema_id)
            entry = topics.setdefault(channel.topic, {
                'name': channel.topic, 'type': schema.name if schema else '',
                'serialization_format': channel.message_encoding,
                'offered_qos_profiles': load_qos_profiles(
                    channel.metadata.get('offered_qos_profiles')),
                'type_description_hash': channel.metadata.get('topic_type_hash', ''),
                'message_count': 0})
            entry['message_count'] += int(stats.channel_message_counts.get(channel_id, 0))
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    count = int(stats.message_count)
    start = int(stats.message_start_time) if count else 0
    return {'message_count': count, 'starting_time_ns': start,
            'duration_ns': int(stats.message_end_time) - start if count else 0,
            'topics': topics, 'metadata': metadata}


def bag_metadata_from_files(bag_dir: PathLike, paths: Sequence[PathLike],
                            custom_data: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """Return the :func:`metadata_dict` of complete MCAP files ``paths`` of a bag."""
    bag_dir = Path(bag_dir)
    files, topics = [], {}
    starts, ends = [], []
    found_custom: Dict[str, str] = {}
    for path in paths:
        summary = file_summary(path)
        files.append({'path': os.path.relpath(path, bag_dir),
                      'starting_time_ns': summary['starting_time_ns'],
                      'duration_ns': summary['duration_ns'],
                      'message_count': summary['message_count']})
        if summary['message_count']:
            starts.append(summary['starting_time_ns'])
            ends.append(summary['starting_time_ns'] + summary['duration_ns'])
        for name, topic in summary['topics'].items():
            if name in topics:
                topics[name]['message_count'] += topic['message_count']
            else:
                topics[name] = dict(topic)
        found_custom.update(summary['metadata'].get(RUN_METADATA_NAME, {}))
    start = min(starts) if starts else 0
    duration = max(ends) - start if ends else 0
    custom = found_custom if custom_data is None else custom_data
    return metadata_dict(files, list(topics.values()), start, duration, custom)


def write_metadata_from_files(bag_dir: PathLike, paths: Optional[Sequence[PathLike]] = None,
                              custom_data: Optional[Mapping[str, Any]] = None) -> Path:
    """Write ``metadata.yaml`` from the summaries of the bag's complete MCAP files."""
    bag_dir = Path(bag_dir)
    if paths is None:
        paths = sorted(bag_dir.glob('*.mcap'), key=lambda p: (_split_index(p), p.name))
    metadata = bag_metadata_from_files(bag_dir, paths, custom_data)
    path = bag_dir / METADATA_FILE
    temporary = path.with_name(METADATA_FILE + '.tmp')
    temporary.write_text(dump_metadata(metadata))
    os.replace(temporary, path)
    return path


def read_unfinished(path: PathLike) -> Dict[str, Any]:
    """
    Read an MCAP file with the stream reader up to its last complete record.

    Returns ``{'header', 'schemas', 'channels', 'messages', 'metadata', 'complete',
    'error'}``: schemas and channels by id, messages in file order, metadata records,
    whether the file reached its footer, and the text of the error that ended the read ('' if
    none). A chunk is decoded only when it is complete, so the messages are exactly those
    of the complete chunks.
    """
    result: Dict[str, Any] = {'header': None, 'schemas': {}, 'channels': {}, 'messages': [],
                              'metadata': [], 'complete': False, 'error': ''}
    with Path(path).open('rb') as stream:
        reader = StreamReader(stream, emit_chunks=True, validate_crcs=True)
        try:
            for record in reader.records:
                records = [record]
                if isinstance(record, Chunk):
                    records = breakup_chunk(record, validate_crc=True)
                for item in records:
                    _collect(result, item)
            result['complete'] = True
        except (McapError, EOFError, struct.error, ValueError, OSError,
                zstandard.ZstdError) as error:
            result['error'] = f'{type(error).__name__}: {error}'
    return result


def _collect(result: Dict[str, Any], record: Any) -> None:
    if isinstance(record, Schema):
        result['schemas'][record.id] = record
    elif isinstance(record, Channel):
        result['channels'][record.id] = record
    elif isinstance(record, Message):
        result['messages'].append(record)
    elif isinstance(record, Metadata):
        result['metadata'].append(record)
    elif type(record).__name__ == 'Header':
        result['header'] = record


def rewrite_mcap(content: Mapping[str, Any], output: PathLike,
                 chunk_size: int = DEFAULT_CHUNK_SIZE) -> int:
    """Write the records of :func:`read_unfinished` as a complete MCAP file; return messages."""
    header = content.get('header')
    profile = header.profile if header is not None else PROFILE
    library = header.library if header is not None else 'nv_recording.bag'
    written = 0
    with Path(output).open('wb') as stream:
        writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile=profile, library=library)
        schema_ids = {old: writer.register_schema(s.name, s.encoding, s.data)
                      for old, s in sorted(content['schemas'].items())}
        channel_ids = {}
        for old, channel in sorted(content['channels'].items()):
            channel_ids[old] = writer.register_channel(
                channel.topic, channel.message_encoding, schema_ids.get(channel.schema_id, 0),
                dict(channel.metadata))
        for message in content['messages']:
            if message.channel_id not in channel_ids:
                continue
            writer.add_message(channel_ids[message.channel_id], message.log_time,
                               message.data, message.publish_time, message.sequence)
            written += 1
        for record in content['metadata']:
            writer.add_metadata(record.name, dict(record.metadata))
        writer.finish()
    return written


def repair(bag_dir: PathLike, keep_original: bool = True) -> Dict[str, Any]:
    """
    Rebuild an unfinished recording: complete MCAP files, then ``metadata.yaml``.

    Every ``*.mcap`` of ``bag_dir`` without a readable summary is read up to its last
    complete chunk and rewritten in place with summary and indexes (the unfinished original
    is kept as ``<file>.mcap.unfinished`` if ``keep_original``). A file with no message at
    all is left out of the bag. ``metadata.yaml`` is then rebuilt from the files' summaries;
    ``custom_data`` is that of the existing ``metadata.yaml`` if any, else the ``nv_run``
    metadata records. Returns ``{'files': [{'path', 'repaired', 'messages', 'error'}],
    'message_count', 'topics': {name: count}, 'metadata': path}``.
    """
    bag_dir = Path(bag_dir)
    paths = sorted(bag_dir.glob('*.mcap'), key=lambda p: (_split_index(p), p.name))
    if not paths:
        raise BagError(f'{bag_dir}: no MCAP file in the bag directory')
    custom_data = None
    if (bag_dir / METADATA_FILE).is_file():
        try:
            custom_data = read_metadata(bag_dir).get('custom_data') or None
        except BagError:
            custom_data = None
    report_files, kept = [], []
    for path in paths:
        if is_complete(path):
            report_files.append({'path': path.name, 'repaired': False,
                                 'messages': file_summary(path)['message_count'], 'error': ''})
            kept.append(path)
            continue
        content = read_unfinished(path)
        temporary = path.with_name(path.name + '.repair.tmp')
        written = rewrite_mcap(content, temporary)
        if keep_original:
            os.replace(path, path.with_name(path.name + UNFINISHED_SUFFIX))
        os.replace(temporary, path)
        report_files.append({'path': path.name, 'repaired': True, 'messages': written,
                             'error': content['error']})
        if written:
            kept.append(path)
        elif keep_original:
            os.replace(path, path.with_name(path.name + '.empty'))
        else:
            path.unlink()
    if not kept:
        raise BagError(f'{bag_dir}: no complete message in any MCAP file')
    metadata_path = write_metadata_from_files(bag_dir, kept, custom_data)
    metadata = read_metadata(bag_dir)
    return {'files': report_files, 'message_count': metadata['message_count'],
            'topics': {t['topic_metadata']['name']: t['message_count']
                       for t in metadata['topics_with_message_count']},
            'metadata': metadata_path}
