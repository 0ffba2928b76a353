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
Reading recordings back in the ROS tests: finished MCAP files, and a killed recorder's.

``read_finished_mcap(paths)`` decodes every message of finished files (their summary and
indexes, mcap_ros2's CDR decoder); ``stream_read_mcap(path)`` reads an unfinished file with
mcap's stream reader, every record before the cut (:class:`StreamedMcap`);
``topic_counts(bag_dir)`` counts the messages per topic of a bag's files.
"""

import collections
from pathlib import Path
from typing import Dict, NamedTuple, Optional

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory


class StreamedMcap(NamedTuple):
    """The records of an MCAP file read with the stream reader, up to where it ends or is cut."""

    schemas: dict
    channels: dict
    messages: list
    error: Optional[Exception]

    def decoded(self) -> Dict[str, list]:
        """Return topic -> [decoded message] (mcap_ros2's CDR decoder), in file order."""
        decoders = {sid: DecoderFactory().decoder_for('cdr', schema)
                    for sid, schema in self.schemas.items()}
        out = collections.defaultdict(list)
        for message in self.messages:
            channel = self.channels[message.channel_id]
            out[channel.topic].append(decoders[channel.schema_id](message.data))
        return out


def stream_read_mcap(path) -> StreamedMcap:
    """Read an unfinished file with mcap's stream reader: every record before the cut."""
    schemas, channels, messages = {}, {}, []
    error = None
    with open(path, 'rb') as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except (McapError, EOFError) as cut:
            error = cut
    return StreamedMcap(schemas, channels, messages, error)


def read_finished_mcap(paths) -> Dict[str, list]:
    """Decode every message of finished files (summary, indexes; mcap_ros2): topic -> [msg]."""
    decoded = collections.defaultdict(list)
    for path in paths:
        with open(path, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            assert reader.get_summary() is not None
            for schema, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
                assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
                decoded[channel.topic].append(msg)
    return decoded


def topic_counts(bag_dir: Path) -> Dict[str, int]:
    """Return the messages per topic of a bag's MCAP files (the mcap package's reader)."""
    counts: Dict[str, int] = {}
    for path in sorted(Path(bag_dir).glob('*.mcap')):
        with open(path, 'rb') as stream:
            for _, channel, _ in make_reader(stream).iter_messages():
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts
