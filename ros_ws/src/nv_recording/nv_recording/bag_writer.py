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
The recorder's MCAP files without ROS: the writer and its thread.

:class:`BagWriter` writes the files, :class:`BackgroundWriter` runs it in a thread of its own.
The node (:mod:`nv_recording.recorder`) hands them CDR bytes and times; the split rules, the
writer thread and what happens on an error are described on the classes.
"""

import collections
from pathlib import Path
import signal
import threading
from typing import Any, Deque, Dict, List, Optional, Tuple

from mcap.writer import CompressionType, Writer
from nv_recording import bag

#: Signals blocked in the writer thread (delivered to the main thread), so that a stop never
#: interrupts a record half-way.
HELD_SIGNALS = {signal.SIGINT, signal.SIGTERM}


class _Topic:
    """A recorded topic: its type, schema text, channel metadata, counters."""

    def __init__(self, name: str, type_name: str, definition: str,
                 metadata: Dict[str, str]) -> None:
        self.name = name
        self.type_name = type_name
        self.definition = definition
        self.metadata = metadata
        self.count = 0


class BagWriter:
    """
    The MCAP files of one bag: channels, messages, run metadata, splits, ``metadata.yaml``.

    ROS-free (the node hands it bytes and times). ``split_size_bytes`` / ``split_duration_ns``
    (0: off) start a new file ``<name>_<k>.mcap`` with every channel registered again.
    """

    def __init__(self, bag_dir: Path, *, chunk_size: int = bag.DEFAULT_CHUNK_SIZE,
                 compression: CompressionType = CompressionType.ZSTD,
                 split_size_bytes: int = 0, split_duration_ns: int = 0,
                 library: str = 'nv_recording.recorder') -> None:
        self.bag_dir = Path(bag_dir)
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self._chunk_size = chunk_size
        self._compression = compression
        self._split_size = split_size_bytes
        self._split_duration = split_duration_ns
        self._library = library
        self.topics: Dict[str, _Topic] = {}
        self.files: List[Dict[str, Any]] = []
        self.run: Dict[str, str] = {}
        self.bytes = 0
        self.messages = 0
        self._stream: Any = None
        self._writer: Optional[Writer] = None
        self._schemas: Dict[str, int] = {}
        self._channels: Dict[str, int] = {}
        self._file: Dict[str, Any] = {}
        self.closed = False
        self._open(0)

    @property
    def path(self) -> Path:
        """Return the MCAP file being written."""
        return self.bag_dir / self._file['path']

    @property
    def file_count(self) -> int:
        """Return the number of MCAP files begun (finished ones and the current one)."""
        return len(self.files) + (0 if self.closed else 1)

    def _open(self, index: int) -> None:
        name = bag.split_file_name(self.bag_dir, index)
        self._stream = (self.bag_dir / name).open('wb')
        self._writer = Writer(self._stream, chunk_size=self._chunk_size,
                              compression=self._compression)
        self._writer.start(profile=bag.PROFILE, library=self._library)
        self._schemas, self._channels = {}, {}
        self._file = {'path': name, 'index': index, 'start': None, 'first': None,
                      'last': None, 'counts': {}}
        for topic in self.topics.values():
            self._register(topic)
        if self.run:
            self._writer.add_metadata(bag.RUN_METADATA_NAME, dict(self.run))

    def _register(self, topic: _Topic) -> None:
        if topic.type_name not in self._schemas:
            self._schemas[topic.type_name] = self._writer.register_schema(
                topic.type_name, bag.SCHEMA_ENCODING, topic.definition.encode())
        self._channels[topic.name] = self._writer.register_channel(
            topic.name, bag.MESSAGE_ENCODING, self._schemas[topic.type_name],
            dict(topic.metadata))

    def add_topic(self, name: str, type_name: str, definition: str,
                  metadata: Dict[str, str]) -> None:
        """Register a topic (its schema once per type) in the current and later files."""
        topic = _Topic(name, type_name, definition, metadata)
        self.topics[name] = topic
        self._register(topic)

    def write(self, name: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """
        Write one message of topic ``name`` (registered); split first if due.

        By duration: a new file when the current file's first message (the first written, by
        its log time) is ``split_duration_ns`` or more older than this one (rosbag2's rule).
        Log times of different topics may arrive out of order (each is its reception time),
        so a file can hold a message older than its first one; that does not move its start.
        """
        topic = self.topics[name]
        start = self._file['start']
        if (self._split_duration and start is not None
                and log_time_ns - start >= self._split_duration):
            self._split()
        first = self._file['first']
        if self._file['start'] is None:
            self._file['start'] = log_time_ns
        topic.count += 1
        self._writer.add_message(self._channels[name], log_time_ns, data, publish_time_ns,
                                 topic.count & 0xFFFFFFFF)
        self.messages += 1
        self.bytes += len(data)
        record = self._file
        record['first'] = log_time_ns if first is None else min(first, log_time_ns)
        last = record['last']
        record['last'] = log_time_ns if last is None else max(last, log_time_ns)
        record['counts'][name] = record['counts'].get(name, 0) + 1
        if self._split_size and self._stream.tell() >= self._split_size:
            self._split()

    def set_run_metadata(self, run: Dict[str, str]) -> None:
        """Write the run metadata record (again) into the current file."""
        self.run = dict(run)
        self._writer.add_metadata(bag.RUN_METADATA_NAME, dict(self.run))

    def flush(self) -> None:
        """Write the chunk in progress (if any) and hand the file's bytes to the OS."""
        self._writer.flush()

    def _file_entry(self) -> Dict[str, Any]:
        record = self._file
        first = record['first'] or 0
        return {'path': record['path'], 'starting_time_ns': first,
                'duration_ns': (record['last'] - first) if record['last'] else 0,
                'message_count': sum(record['counts'].values()), 'counts': record['counts']}

    def _topic_entries(self, counts: Dict[str, int]) -> List[Dict[str, Any]]:
        return [{'name': t.name, 'type': t.type_name, 'message_count': counts.get(t.name, 0),
                 'offered_qos_profiles': t.metadata.get('offered_qos_profiles', ''),
                 'type_description_hash': t.metadata.get('topic_type_hash', '')}
                for t in self.topics.values()]

    def _finish_file(self) -> None:
        entry = self._file_entry()
        # rosbag2's own record, so that the bare .mcap describes itself as rosbag2 writes it.
        metadata = bag.metadata_dict([entry], self._topic_entries(entry['counts']),
                                     entry['starting_time_ns'], entry['duration_ns'],
                                     self.run)
        self._writer.add_metadata(bag.ROSBAG2_METADATA_NAME, {
            'serialized_metadata': bag.dump_metadata(metadata)})
        self._writer.finish()
        self._stream.close()
        self.files.append(entry)

    def _split(self) -> None:
        self._finish_file()
        self._open(self._file['index'] + 1)

    def close(self) -> Path:
        """Finish the current file and write ``metadata.yaml``; return its path."""
        if self.closed:
            return self.bag_dir / bag.METADATA_FILE
        self.closed = True
        self._finish_file()
        totals: Dict[str, int] = {}
        for entry in self.files:
            for name, count in entry['counts'].items():
                totals[name] = totals.get(name, 0) + count
        timed = [f for f in self.files if f['message_count']]
        start = min((f['starting_time_ns'] for f in timed), default=0)
        end = max((f['starting_time_ns'] + f['duration_ns'] for f in timed), default=0)
        return bag.write_metadata(self.bag_dir, self.files, self._topic_entries(totals), start,
                                  end - start if timed else 0, self.run)


class BackgroundWriter:
    """
    A :class:`BagWriter` driven by a thread of its own: the node's callbacks only queue.

    Every call (:meth:`submit` of a ``BagWriter`` method name and its arguments) is run in
    order by the thread ``bag-writer``, so that the compression of chunks, the end of a split
    file (its last chunk, summary and indexes) and the opening of the next never hold up the
    executor, which meanwhile takes the messages that arrive (the subscriptions' queues do not
    overflow while a file is closed). The queue has no bound: it holds what the disk has not
    yet taken (its longest length is ``peak_backlog``). SIGINT and SIGTERM are blocked in the
    thread (delivered to the main thread), so a write is never interrupted half-way. The first
    error of a call (a full disk) is kept in ``error`` and every later call is skipped but the
    ``close``, which is still tried (what was written before stays readable).
    """

    #: Longest wait of :meth:`close` for the thread to finish the bag [s].
    CLOSE_TIMEOUT_S = 60.0
    #: The thread takes the queue at least this often [s] ...
    PERIOD_S = 0.02
    #: ... and at once when this many calls wait (a message does not wake it: waking the
    #: thread per message hands the GIL back and forth and starves the executor).
    WAKE_AT = 1000

    def __init__(self, writer: BagWriter) -> None:
        self.writer = writer
        self.error: Optional[str] = None
        self.peak_backlog = 0
        self._queue: Deque[Tuple[Optional[str], Tuple[Any, ...]]] = collections.deque()
        self._wake = threading.Condition()
        self._urgent = False                    # a call other than a write is queued
        self._thread = threading.Thread(target=self._run, name='bag-writer', daemon=True)
        self._thread.start()

    @property
    def backlog(self) -> int:
        """Return the number of calls queued and not yet run."""
        return len(self._queue)

    def submit(self, method: str, *args: Any) -> None:
        """Queue ``writer.<method>(*args)`` (taken within :attr:`PERIOD_S`)."""
        queue = self._queue
        queue.append((method, args))          # deque.append: atomic, no lock needed
        if len(queue) > self.peak_backlog:
            self.peak_backlog = len(queue)
        if len(queue) >= self.WAKE_AT or method != 'write':
            with self._wake:
                self._urgent = method != 'write'
                self._wake.notify()

    def _run(self) -> None:
        signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
        queue = self._queue
        while True:
            with self._wake:                    # a pass every PERIOD_S: messages in batches
                if len(queue) < self.WAKE_AT and not self._urgent:
                    self._wake.wait(self.PERIOD_S)
                self._urgent = False
            calls = []
            while queue:                        # popleft: atomic against the appends
                calls.append(queue.popleft())
            for method, args in calls:
                if method is None:
                    return
                if self.error is not None and method != 'close':
                    continue
                try:
                    getattr(self.writer, method)(*args)
                except Exception as error:      # noqa: B902 (kept, reported; the node runs on)
                    self.error = self.error or f'{method}: {type(error).__name__}: {error}'

    def close(self) -> bool:
        """Queue the bag's end, wait for the thread; return whether it finished in time."""
        self._queue.append(('close', ()))
        self._queue.append((None, ()))
        with self._wake:
            self._urgent = True
            self._wake.notify()
        self._thread.join(self.CLOSE_TIMEOUT_S)
        return not self._thread.is_alive()
