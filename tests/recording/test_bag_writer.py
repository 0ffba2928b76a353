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
The recorder's bag writer without ROS: split rules, the background thread, errors.

Messages are handed to :class:`nv_recording.bag_writer.BagWriter` as the node hands them (CDR
bytes, log and publish times); the files are read back with the ``mcap`` reader.
"""

from mcap.reader import make_reader
from nv_recording import bag
from nv_recording.bag_writer import BackgroundWriter, BagWriter
import pytest

DEFINITION = 'float64 temperature\nfloat64 variance\n'
MS = 1_000_000


def _writer(tmp_path, **options):
    writer = BagWriter(tmp_path / 'bag', **options)
    for topic in ('/nv/a', '/nv/b'):
        writer.add_topic(topic, 'sensor_msgs/msg/Temperature', DEFINITION, {})
    return writer


def _files(bag_dir):
    """Return [(file name, [(topic, log time)])] of every MCAP file, in split order."""
    out = []
    for path in bag.mcap_paths(bag_dir):
        with open(path, 'rb') as stream:
            messages = [(channel.topic, message.log_time) for _, channel, message
                        in make_reader(stream).iter_messages(log_time_order=False)]
        out.append((path.name, messages))
    return out


def test_a_split_by_duration_counts_from_the_first_message_of_the_file(tmp_path):
    # Two topics whose log times interleave out of order by up to 30 ms (each a reception
    # time, taken late on a busy machine): files of 100 ms of arrivals each, none empty.
    writer = _writer(tmp_path, split_duration_ns=100 * MS)
    sent = []
    for k in range(100):                             # 1 s: a every 10 ms, b 30 ms behind
        sent.append(('/nv/a', (10 * k + 30) * MS))
        sent.append(('/nv/b', 10 * k * MS))
    for topic, log_time in sent:
        writer.write(topic, b'\0' * 20, log_time, log_time)
    writer.close()
    files = _files(tmp_path / 'bag')
    # The first message of a file starts it; a message 100 ms or more after that starts the
    # next: 10 files (not one per late message, as the oldest-message rule gave).
    assert len(files) == 10
    starts = [messages[0][1] for _, messages in files]
    assert all(b - a >= 100 * MS for a, b in zip(starts, starts[1:]))
    assert [m for _, messages in files for m in messages] == sent      # every one, in order


def test_a_split_by_size_starts_a_file_once_the_current_one_holds_the_size(tmp_path):
    writer = _writer(tmp_path, split_size_bytes=4000, chunk_size=1024)
    for k in range(400):
        writer.write('/nv/a', bytes(range(100)), k * MS, k * MS)
    writer.close()
    files = _files(tmp_path / 'bag')
    assert len(files) > 3
    assert sum(len(messages) for _, messages in files) == 400
    sizes = [path.stat().st_size for path in bag.mcap_paths(tmp_path / 'bag')]
    # Each closed file passed the size with its last message (plus its chunk and summary).
    assert all(size >= 4000 for size in sizes[:-1]), sizes


def test_the_background_writer_writes_every_call_in_order_and_finishes_the_bag(tmp_path):
    background = BackgroundWriter(BagWriter(tmp_path / 'bag', split_duration_ns=50 * MS))
    background.submit('add_topic', '/nv/a', 'sensor_msgs/msg/Temperature', DEFINITION, {})
    for k in range(2000):
        background.submit('write', '/nv/a', b'\1' * 30, k * MS, k * MS)
    assert background.close()
    assert background.error is None and background.peak_backlog >= 1
    files = _files(tmp_path / 'bag')
    assert len(files) == 40
    assert [t for _, messages in files for _, t in messages] == [k * MS for k in range(2000)]
    assert (tmp_path / 'bag' / bag.METADATA_FILE).exists()


def test_an_error_of_the_writer_is_kept_and_later_calls_are_skipped(tmp_path):
    background = BackgroundWriter(_writer(tmp_path))
    background.submit('write', '/nv/unknown', b'', 1, 1)         # no such topic: KeyError
    background.submit('write', '/nv/a', b'\0' * 20, 2, 2)
    assert background.close()
    assert background.error is not None and 'KeyError' in background.error
    assert background.writer.messages == 0                       # the write after it skipped
    assert (tmp_path / 'bag' / bag.METADATA_FILE).exists()       # the bag still finished


@pytest.mark.parametrize('bad', ['', 'not_a_method'])
def test_an_unknown_call_is_an_error_not_a_crash(tmp_path, bad):
    background = BackgroundWriter(_writer(tmp_path))
    background.submit(bad)
    assert background.close()
    assert 'AttributeError' in background.error
