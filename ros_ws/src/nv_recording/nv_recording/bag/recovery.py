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
The repair of an unfinished recording, and ``metadata.yaml`` from the files' summaries.

An MCAP file without its summary is read with mcap's stream reader up to its last complete
record (:func:`read_unfinished`) and rewritten complete (:func:`rewrite_mcap`).
"""

import os
from pathlib import Path
import struct
from typing import Any, Dict, Mapping, Optional, Sequence

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
from mcap.writer import CompressionType, Writer
from nv_recording.bag.constants import BagError, DEFAULT_CHUNK_SIZE, METADATA_FILE, PathLike, \
    PROFILE, RUN_METADATA_NAME, UNFINISHED_SUFFIX
from nv_recording.bag.layout import _split_index, dump_metadata, metadata_dict, read_metadata
from nv_recording.bag.qos import load_qos_profiles
import zstandard

_MCAP_MAGIC = b'\x89MCAP0\r\n'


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
