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
The reader of ``nv-replay``: a bag's files (:class:`Bag`) and its content (:class:`Recording`).

A bag is a directory in the rosbag2 layout, whose MCAP files are taken in split order by the
bag helpers (:func:`nv_recording.bag.mcap_paths`), or one ``.mcap`` file. It is read with
``mcap`` and ``mcap_ros2.decoder`` (no rclpy anywhere in the import chain), the messages turned
into dicts by :mod:`nv_bridge.from_msg` (the nodes' own, duck-typed code).

What the wire carried is read as it is. A message that does not decode (its CDR against the
channel's schema), whose type has no decoder, that has another type than the replay expects on
its topic, or that does not convert (a malformed program: ``nv_core``'s checks) is *invalid*:
counted and listed (:attr:`Recording.invalid`: topic, log time, type, reason) and left out; the
rest is analysed. An unfinished recording (the recorder was killed: a file without its
summary, an empty last file) is read as it is, with a warning (:attr:`Bag.warnings`) naming
``nv-replay repair``: every complete chunk of every file, in split order; an empty file is
skipped.

Memory. The recording is read once, in file order, with mcap's stream reader (one chunk at a
time), and each message becomes at once a row of a compact column table
(:class:`nv_recording.replay.table.Table`); a re-estimation runs during that pass. What is
kept is ~0.1 kB per message, not the messages (an hour of the default demo is about a
million batches).
"""

import array
import json
import math
from pathlib import Path
import struct
import sys
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple, TYPE_CHECKING

from mcap.exceptions import McapError
from mcap.reader import make_reader, NonSeekingReader
from mcap.records import Metadata
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from nv_bridge.from_msg import FISHER_DIAGNOSTICS, header_to_dict, MSG_TO_DICT, PHOTON_COUNTS, \
    program_from_msg, PROGRAM_STATUS, PULSE_PROGRAM, pulse_program_msg_to_dict, \
    TEMPERATURE_ESTIMATE
from nv_core.errors import NVCoreError
from nv_core.parameters import ZERO_CELSIUS_K
from nv_recording import bag as bag_module
from nv_recording.bag.recovery import is_complete
from nv_recording.replay.errors import one_line, PROGRAM, ReplayError
from nv_recording.replay.table import MultiMap, Table
from tqdm import tqdm
import zstandard

if TYPE_CHECKING:                                  # pragma: no cover
    from nv_recording.replay.estimation import Replay

#: The magic bytes that open an MCAP file.
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: Name of the MCAP metadata record that holds the run metadata (the recorder writes it).
RUN_METADATA = bag_module.RUN_METADATA_NAME
#: The other message types the replay reads.
TEMPERATURE = 'sensor_msgs/msg/Temperature'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
#: Nanoseconds per second.
NS_PER_S = 10 ** 9

_READ_ERRORS = (McapError, OSError, EOFError, ValueError, struct.error, IndexError, KeyError,
                UnicodeDecodeError, AssertionError, zstandard.ZstdError)
#: What a malformed message raises while it is decoded or turned into a dict.
_MESSAGE_ERRORS = (NVCoreError, ValueError, TypeError, KeyError, IndexError, AttributeError,
                   OverflowError, struct.error, UnicodeDecodeError, AssertionError, EOFError)
#: States of a file of a bag (:func:`file_state`).
COMPLETE, UNFINISHED, EMPTY, NOT_MCAP = 'complete', 'unfinished', 'empty', 'not MCAP'


def file_state(path: Path) -> str:
    """
    Return the state of an MCAP file: complete, unfinished, empty or not MCAP.

    Empty: no byte past (a part of) the magic, as the recorder's last file after a SIGKILL.
    Unfinished: the magic and records, but no footer or no readable summary.
    """
    with open(path, 'rb') as fh:
        head = fh.read(len(MCAP_MAGIC) + 1)
    if len(head) <= len(MCAP_MAGIC) and MCAP_MAGIC.startswith(head):
        return EMPTY
    if not head.startswith(MCAP_MAGIC):
        return NOT_MCAP
    return COMPLETE if is_complete(path) else UNFINISHED


def lab_ns(lab_s: float) -> int:
    """Return lab time [s] as the nodes stamp it [ns] (``Time(nanoseconds=round(s * 1e9))``)."""
    return int(round(lab_s * 1e9))


def _temperature_to_dict(msg: Any) -> Dict[str, Any]:
    return {'header': header_to_dict(msg.header), 'temperature': float(msg.temperature),
            'variance': float(msg.variance)}


def _level(value: Any) -> int:
    if isinstance(value, (bytes, bytearray)):
        return int(value[0]) if value else 0
    return int(value)


def _diagnostics_to_dicts(msg: Any) -> List[Dict[str, Any]]:
    header = header_to_dict(msg.header)
    return [{'stamp_ns': header['stamp_ns'], 'name': str(status.name),
             'level': _level(status.level), 'message': str(status.message),
             'hardware_id': str(status.hardware_id),
             'values': {str(kv.key): str(kv.value) for kv in status.values}}
            for status in msg.status]


class Bag:
    """
    A recording: its MCAP files, ``metadata.yaml`` (when there is one) and run metadata.

    The files of a bag directory are in split order: ``metadata.yaml``'s
    ``relative_file_paths``, else the ``.mcap`` files by split index
    (:func:`nv_recording.bag.mcap_paths`). An empty file of a bag directory is skipped and an
    unfinished one read up to its last complete chunk, each with a line in :attr:`warnings`;
    a file that is not MCAP at all, or a bag without any readable file, is a bad input.
    """

    def __init__(self, path: str) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise ReplayError(f'{path}: no such file or directory')
        self.metadata: Optional[Dict[str, Any]] = None
        #: One line per file that is not read whole (empty, unfinished).
        self.warnings: List[str] = []
        #: The unfinished files (read with the stream reader up to their last complete chunk).
        self.unfinished: List[Path] = []
        if self.path.is_dir():
            if (self.path / bag_module.METADATA_FILE).is_file():
                try:
                    self.metadata = bag_module.read_metadata(self.path)
                except bag_module.BagError as error:
                    raise ReplayError(str(error)) from None
            try:
                files = bag_module.mcap_paths(self.path)
            except bag_module.BagError:
                raise ReplayError(f'{path}: not a bag (no metadata.yaml naming .mcap files and '
                                  'no .mcap file)') from None
            missing = [str(f) for f in files if not f.is_file()]
            if missing:
                raise ReplayError(f'{path}: metadata.yaml names missing files: '
                                  f'{", ".join(missing)}')
        else:
            files = [self.path]
        repair = (f'{PROGRAM} repair {self.path}' if self.path.is_dir()
                  else f'{PROGRAM} repair <its bag directory>')
        self.files: List[Path] = []
        for name in files:
            state = file_state(name)
            if state == NOT_MCAP:
                raise ReplayError(f'{name}: not an MCAP file')
            if state == EMPTY:
                self.warnings.append(f'{name}: empty (the recorder stopped before writing it?):'
                                     f' skipped; {repair} rebuilds the bag without it')
                continue
            if state == UNFINISHED:
                self.unfinished.append(name)
                self.warnings.append(f'{name}: unfinished (no summary: the recorder did not '
                                     f'finish it); read up to its last complete chunk; '
                                     f'{repair} completes it')
            self.files.append(name)
        if not self.files:
            raise ReplayError(f'{path}: no MCAP file with anything in it; an unfinished '
                              f'recording? {repair}')
        self.run = self._run_metadata()

    def _run_metadata(self) -> Dict[str, Any]:
        # The recorder writes the run metadata twice: an MCAP metadata record 'nv_run' and
        # metadata.yaml's custom_data; each value a string, JSON where structured.
        run: Dict[str, Any] = {}
        if self.metadata is not None:
            run.update(_decode_values(self.metadata.get('custom_data') or {}))
        for name in self.files:
            if name in self.unfinished:
                records = _stream_metadata(name)
            else:
                with open(name, 'rb') as fh:
                    reader = make_reader(fh)
                    try:
                        records = list(reader.iter_metadata())
                    except _READ_ERRORS as error:
                        raise ReplayError(f'{name}: cannot read the file ({one_line(error)}); '
                                          f'an unfinished recording? try: {PROGRAM} repair '
                                          f'{self.path}') from None
            for record in records:
                if record.name == RUN_METADATA:
                    run.update(_decode_values(record.metadata))
        return run

    def _summaries(self) -> Optional[List[Any]]:
        # The files' summaries (None if one has none, or cannot be read).
        if self.unfinished:
            return None
        summaries = []
        for name in self.files:
            with open(name, 'rb') as fh:
                try:
                    summary = make_reader(fh).get_summary()
                except _READ_ERRORS:
                    return None
            if summary is None or summary.statistics is None:
                return None
            summaries.append(summary)
        return summaries

    def message_count(self) -> Optional[int]:
        """Return the number of messages the files' summaries state (``None`` if unknown)."""
        summaries = self._summaries()
        if summaries is None:
            return None
        return sum(s.statistics.message_count for s in summaries)

    def topic_counts(self) -> Optional[Dict[str, int]]:
        """Return the messages per topic the summaries state (``None`` if unknown)."""
        summaries = self._summaries()
        if summaries is None:
            return None
        counts: Dict[str, int] = {}
        for summary in summaries:
            for channel_id, n in summary.statistics.channel_message_counts.items():
                channel = summary.channels.get(channel_id)
                if channel is not None:
                    counts[channel.topic] = counts.get(channel.topic, 0) + n
        return counts

    def counts_topic(self) -> Optional[str]:
        """
        Return the topic of the count batches (from the summaries' channels).

        The ``PhotonCounts`` topic whose name ends in ``/counts`` (else the first by name);
        ``/nv/counts`` if the files have no summary; ``None`` if no topic has that type.
        """
        summaries = self._summaries()
        if summaries is None:
            return '/nv/counts'
        topics = set()
        for summary in summaries:
            for channel in summary.channels.values():
                schema = summary.schemas.get(channel.schema_id)
                if schema is not None and schema.name == PHOTON_COUNTS:
                    topics.add(channel.topic)
        topics = sorted(topics)
        return next((t for t in topics if t.endswith('/counts')), topics[0] if topics else None)

    def messages(self, quiet: bool = True, progress: bool = False
                 ) -> Iterator[Tuple[str, str, int, Any, str]]:
        """
        Yield ``(topic, type name, log time [ns], decoded message, error)`` in file order.

        ``error`` is '' for a decoded message; for one that does not decode (or whose type
        has no decoder) the message is None and ``error`` says why. An unfinished file ends
        at its last complete chunk (a line in :attr:`warnings` says how many messages it
        gave). A progress bar (tqdm, messages read of the summaries' count) goes to stderr
        when stderr is a terminal or ``progress`` is set, unless ``quiet``.
        """
        bar = tqdm(total=self.message_count(), unit='msg', file=sys.stderr, leave=False,
                   disable=quiet or not (progress or sys.stderr.isatty()),
                   desc=self.path.name, mininterval=0.5)
        try:
            for name in self.files:
                read = 0
                decoders = _Decoders()           # schema ids are those of one file
                with open(name, 'rb') as fh:
                    # A stream reader: one chunk at a time, in file order (mcap's seeking
                    # reader, in file order, decompresses and queues the whole file first).
                    reader = NonSeekingReader(fh)
                    try:
                        for schema, channel, message in reader.iter_messages(
                                log_time_order=False):
                            bar.update(1)
                            read += 1
                            decoded, error = decoders.decode(schema, channel, message.data)
                            yield (channel.topic, schema.name if schema else '',
                                   message.log_time, decoded, error)
                    except _READ_ERRORS as error:
                        if name not in self.unfinished:
                            raise ReplayError(
                                f'{name}: cannot read the file ({one_line(error)}); an '
                                f'unfinished recording? try: {PROGRAM} repair '
                                f'{self.path}') from None
                        self.warnings.append(f'{name}: {read} messages read, up to its last '
                                             f'complete chunk')
        finally:
            bar.close()


class _Decoders:
    """The CDR decoders of the channels (mcap_ros2), built once per schema; errors kept."""

    def __init__(self) -> None:
        self._factory = DecoderFactory()
        self._by_schema: Dict[Tuple[int, str], Tuple[Any, str]] = {}

    def decode(self, schema: Any, channel: Any, data: bytes) -> Tuple[Any, str]:
        """Return ``(decoded, '')``, or ``(None, reason)`` for a message that does not decode."""
        key = (schema.id if schema is not None else 0, channel.message_encoding)
        entry = self._by_schema.get(key)
        if entry is None:
            try:
                decoder = self._factory.decoder_for(channel.message_encoding, schema)
                entry = (decoder, '' if decoder is not None else (
                    f'no decoder for encoding {channel.message_encoding!r}'))
            except Exception as error:          # noqa: B902 (a schema that does not parse)
                entry = (None, f'no decoder for {schema.name if schema else "?"}: '
                               f'{one_line(error)}')
            self._by_schema[key] = entry
        decoder, reason = entry
        if decoder is None:
            return None, reason
        try:
            return decoder(data), ''
        except Exception as error:              # noqa: B902 (whatever the CDR makes it raise)
            return None, f'does not decode: {one_line(error)}'


def _stream_metadata(path: Path) -> List[Any]:
    # The metadata records of an unfinished file, up to its last complete record.
    records = []
    with open(path, 'rb') as fh:
        try:
            for record in StreamReader(fh, emit_chunks=True).records:
                if isinstance(record, Metadata):
                    records.append(record)
        except _READ_ERRORS:
            pass
    return records


def _decode_values(values: Dict[str, Any]) -> Dict[str, Any]:
    out = {}
    for key, value in values.items():
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except ValueError:
                pass
        out[str(key)] = value
    return out


_NO_STAMP = -2 ** 63


def _lab_key(lab_s: float) -> int:
    return lab_ns(lab_s) if math.isfinite(lab_s) else _NO_STAMP


class Recording:
    """
    Everything of a bag the analysis uses, read in one pass in file order, kept compact.

    Each message becomes, on arrival, a row of its table (:class:`Table`) and is then
    dropped, so a long recording is never held whole in memory. ``replay`` (a
    :class:`nv_recording.replay.estimation.Replay`) sees every batch of the counts topic
    during the pass; ``keep_counts`` keeps the counts' rows (``counts.csv``).
    """

    def __init__(self, bag: Bag, quiet: bool = True, *, replay: Optional['Replay'] = None,
                 keep_counts: bool = False, progress: bool = False) -> None:
        self.bag = bag
        self.topics: Dict[str, Dict[str, Any]] = {}
        self.first_log_ns: Optional[int] = None
        self.last_log_ns: Optional[int] = None
        self.batches = 0
        self.first_lab_start_s: Optional[float] = None
        self.last_lab_end_s: Optional[float] = None
        self.counts = Table()          # one row per batch (with keep_counts)
        self.estimates = Table()
        self.fisher = Table()
        self.programs = Table()
        self.status = Table()
        self.truth = Table()
        self.temperature = Table()
        self.diagnostics = Table()
        #: One row per invalid message: log time, topic, type, reason (see the module).
        self.invalid = Table()
        self._replay = replay
        self._keep_counts = keep_counts
        self._batch_mid_ns = array.array('q')
        self._batch_end_ns = array.array('q')
        self._batch_program = array.array('l')      # index into self._used
        self._used: Dict[str, Dict[str, Any]] = {}   # programs run, by content hash
        self._program_index: Dict[str, int] = {}     # content hash -> index in self._used
        self._first_batch: Dict[str, Any] = {}       # content hash -> its first message
        self._changes: List[Dict[str, Any]] = []
        self._estimates_with_truth: Optional[Table] = None
        self.counts_topic = bag.counts_topic()
        ns = self.counts_topic.rsplit('/', 1)[0] if self.counts_topic else '/nv'
        self.namespace = ns or '/'
        self._wanted = {
            (PHOTON_COUNTS, self.counts_topic): self._on_counts,
            (TEMPERATURE_ESTIMATE, f'{ns}/estimate'): self._on_result(
                TEMPERATURE_ESTIMATE, self.estimates),
            (FISHER_DIAGNOSTICS, f'{ns}/fisher'): self._on_result(
                FISHER_DIAGNOSTICS, self.fisher),
            (PROGRAM_STATUS, f'{ns}/program_status'): self._on_result(
                PROGRAM_STATUS, self.status),
            (PULSE_PROGRAM, f'{ns}/program'): self._on_program,
            (TEMPERATURE, f'{ns}/sim/true_temperature'): self._on_temperature(self.truth),
            (TEMPERATURE, f'{ns}/temperature'): self._on_temperature(self.temperature),
        }
        expected = {topic: type_name for type_name, topic in self._wanted}
        for topic, type_name, log_ns, msg, error in bag.messages(quiet, progress):
            entry = self.topics.get(topic)
            if entry is None:
                entry = self.topics[topic] = {'type': type_name, 'count': 0}
            entry['count'] += 1
            if self.first_log_ns is None or log_ns < self.first_log_ns:
                self.first_log_ns = log_ns
            if self.last_log_ns is None or log_ns > self.last_log_ns:
                self.last_log_ns = log_ns
            if error:
                self._invalid(log_ns, topic, type_name, error)
                continue
            handler = self._wanted.get((type_name, topic))
            try:
                if handler is not None:
                    handler(log_ns, msg)
                elif topic in expected:
                    self._invalid(log_ns, topic, type_name,
                                  f'type {type_name}, expected {expected[topic]}: not analysed')
                elif type_name == DIAGNOSTIC_ARRAY:
                    rows = _diagnostics_to_dicts(msg)
                    for row in rows:
                        self.diagnostics.append({'log_time_ns': log_ns, **row})
            except _MESSAGE_ERRORS as failure:
                self._invalid(log_ns, topic, type_name, f'does not convert: {one_line(failure)}'
                              if not isinstance(failure, NVCoreError)
                              else f'does not convert: {failure}')

    def _invalid(self, log_ns: int, topic: str, type_name: str, reason: str) -> None:
        self.invalid.append({'log_time_ns': log_ns, 'topic': topic, 'type': type_name,
                             'reason': ' '.join(reason.split())})

    def topics_not_analysed(self) -> List[str]:
        """Return the recorded topics the replay has no use for (counted only)."""
        used = {topic for _, topic in self._wanted}
        return sorted(t for t, entry in self.topics.items()
                      if t not in used and entry['type'] != DIAGNOSTIC_ARRAY)

    def invalid_summary(self, limit: int = 100) -> Dict[str, Any]:
        """Return the invalid messages: their count, per topic, and the first ``limit``."""
        rows = list(self.invalid.rows())
        per_topic: Dict[str, int] = {}
        for row in rows:
            per_topic[row['topic']] = per_topic.get(row['topic'], 0) + 1
        return {'count': len(rows), 'per_topic': per_topic, 'listed': rows[:limit]}

    # ------------------------------------------------------------------ handlers
    def _on_counts(self, log_ns: int, msg: Any) -> None:
        record = MSG_TO_DICT[PHOTON_COUNTS](msg)
        embedded = record['program']
        program = embedded['program']
        key = embedded['content_hash']
        start, end = record['lab_time_start_s'], record['lab_time_end_s']
        row = self._used.get(key)
        if row is None:
            row = self._used[key] = {
                'content_hash': key, 'program_id': embedded['program_id'],
                'protocol': program['protocol'], 'depth': program['depth'],
                'tau_s': program['tau_s'],
                'operating_temperature_k': program['operating_temperature_k'],
                'mw_frequency_hz': program['mw_frequency_hz'], 'shots': program['shots'],
                't_init_s': program['t_init_s'], 't_read_s': program['t_read_s'],
                't_dead_s': program['t_dead_s'], 't_dose_s': program['t_dose_s'],
                't_p_s': program['t_p_s'], 'batches': 0, 'shots_run': 0,
                'first_lab_time_s': start, 'last_lab_time_s': end}
            self._first_batch[key] = msg
        row['batches'] += 1
        row['shots_run'] += record['shots']
        row['last_lab_time_s'] = end
        if not self._changes or self._changes[-1]['content_hash'] != key:
            self._changes.append({'lab_time_s': start, 'content_hash': key,
                                  'program_id': embedded['program_id'],
                                  'protocol': program['protocol'], 'depth': program['depth'],
                                  'tau_s': program['tau_s'],
                                  'operating_temperature_k': program[
                                      'operating_temperature_k']})
        index = self.batches
        self.batches += 1
        if self.first_lab_start_s is None:
            self.first_lab_start_s = start
        self.last_lab_end_s = end
        self._batch_mid_ns.append(_lab_key(0.5 * (start + end)))
        self._batch_end_ns.append(_lab_key(end))
        self._batch_program.append(self._program_index.setdefault(key,
                                                                  len(self._program_index)))
        if self._keep_counts:
            shots = record['shots']
            self.counts.append({
                'log_time_ns': log_ns, 'stamp_ns': record['header']['stamp_ns'],
                'frame_id': record['header']['frame_id'],
                'backend_instance_id': record['backend_instance_id'],
                'batch_seq': record['batch_seq'], 'shots': shots,
                'total_photons': record['total_photons'],
                'mean_photons_per_shot': record['total_photons'] / shots if shots else None,
                'lab_time_start_s': start, 'lab_time_end_s': end,
                'content_hash': key, 'program_id': embedded['program_id'],
                'count_histogram': json.dumps(record['count_histogram'])})
        if self._replay is not None:
            self._replay.feed(record, msg, index)

    @staticmethod
    def _on_result(type_name: str, table: Table):
        convert = MSG_TO_DICT[type_name]

        def handler(log_ns: int, msg: Any) -> None:
            record = convert(msg)
            header = record.pop('header')
            table.append({'log_time_ns': log_ns, 'stamp_ns': header['stamp_ns'],
                          'frame_id': header['frame_id'], **record})
        return handler

    def _on_program(self, log_ns: int, msg: Any) -> None:
        # A program on the topic is a request anyone may send: one that is not a valid
        # program (what a backend rejects as malformed) is invalid, not a program sent.
        program_from_msg(msg)
        record = pulse_program_msg_to_dict(msg)
        self.programs.append({'log_time_ns': log_ns, 'stamp_ns': record['header']['stamp_ns'],
                              'program_id': record['program_id'],
                              'content_hash': record['content_hash'], **record['program']})

    @staticmethod
    def _on_temperature(table: Table):
        def handler(log_ns: int, msg: Any) -> None:
            record = _temperature_to_dict(msg)
            table.append({'log_time_ns': log_ns, 'stamp_ns': record['header']['stamp_ns'],
                          'temperature_k': record['temperature'] + ZERO_CELSIUS_K,
                          'temperature_c': record['temperature'],
                          'variance': record['variance']})
        return handler

    # ------------------------------------------------------------------ derived
    def batch_truth(self) -> List[Optional[float]]:
        """
        Return the truth of each batch, ``None`` where the recording cannot tell it.

        A batch's own truth (``sim/true_temperature`` stamped at its lab midpoint), else, for
        a backend publishing the truth at a rate (``truth_period_s``), the truth interpolated
        linearly in lab time between the nearest batches before and after it that have one,
        in the same run of the lab clock: exact for a constant or linear truth, else within
        the truth's change over one period. A batch before the first or after the last truth
        of its run has none. A run ends where the lab clock goes back (a restarted backend):
        the k-th run of the truth's stamps is that of the k-th run of the batches (a
        restarted backend's clock starts again from 0, so stamps repeat across runs).
        """
        runs: List[MultiMap] = []
        previous = None
        for stamp, value in zip(self.truth.column('stamp_ns'),
                                self.truth.column('temperature_k')):
            if previous is None or stamp < previous:
                runs.append(MultiMap())
            runs[-1].add(stamp, value)
            previous = stamp
        mids = self._batch_mid_ns
        truths: List[Optional[float]] = []
        run = -1
        last: Optional[int] = None      # the last batch with a truth in this run
        waiting: List[int] = []         # the batches since, without one
        for index, key in enumerate(mids):
            if not index or key < mids[index - 1]:       # a run of the lab clock begins
                run, last, waiting = run + 1, None, []
            value = runs[run].take(key) if run < len(runs) else None
            truths.append(value)
            if value is None:
                if last is not None:
                    waiting.append(index)
                continue
            if waiting:
                start, before = mids[last], truths[last]
                slope = (value - before) / (key - start)
                for between in waiting:
                    truths[between] = before + slope * (mids[between] - start)
            last, waiting = index, []
        return truths

    def batch_programs(self) -> Sequence[int]:
        """Return, per batch, the index of its program in :meth:`programs_used`."""
        return self._batch_program

    def first_batch(self, content_hash: str) -> Any:
        """Return the first recorded ``PhotonCounts`` message of program ``content_hash``."""
        return self._first_batch[content_hash]

    def estimates_with_truth(self) -> Table:
        """Return the recorded estimates, each with the truth of the batch it ends."""
        if self._estimates_with_truth is None:
            table = MultiMap()
            for key, truth in zip(self._batch_end_ns, self.batch_truth()):
                table.add(key, truth)
            self._estimates_with_truth = self.estimates.with_columns({
                'true_temperature_k': [table.take(s) for s in self.estimates.column(
                    'stamp_ns')]})
        return self._estimates_with_truth

    def programs_used(self) -> List[Dict[str, Any]]:
        """Return one row per program run (from the counts), in order of first use."""
        ids: Dict[str, str] = {}
        for key, program_id in zip(self.programs.column('content_hash'),
                                   self.programs.column('program_id')):
            ids.setdefault(key, program_id)
        return [{**row, 'program_id': row['program_id'] or ids.get(key, '')}
                for key, row in self._used.items()]

    def program_changes(self) -> List[Dict[str, Any]]:
        """Return the batches where the running program changed: lab time, hash, protocol."""
        return [dict(change) for change in self._changes]


def recorded_with_truth(recording: Recording) -> Table:
    """Return the recorded estimates, each with the truth of the batch it ends."""
    return recording.estimates_with_truth()
