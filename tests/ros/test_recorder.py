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
The recorder with real processes: a closed-loop run into a bag, read by three readers.

The recorder starts first, then the backend and the estimator; once it records their topics
the sequencer starts, so every batch from ``batch_seq`` 0 on is in the bag. The bag is read by
``mcap_ros2``'s decoder, by ``rosbags`` (``AnyReader`` on the directory, types built from the
bag's own ``ros2msg`` schemas and checked against its RIHS01 hashes) and by rclpy's
``deserialize_message``; the counts must equal ``metadata.yaml``'s and what the publishers
report (the backend's ``batch_seq``, the estimator's batches used), and the probe's messages
must be the recorded ones (or their tail, when the probe matched a publisher later).
A recorder killed with SIGKILL leaves a file that a stream reader reads up to its last
complete chunk, and ``bag.repair`` makes it a bag that the same readers read completely.
The other chunk compressions (``lz4``, ``none``) are recorded from a short synthetic feed and
read by the same readers.
"""

import collections
import json
import signal
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from mcap_read import read_finished_mcap, stream_read_mcap
import numpy as np
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS, RESULTS_QOS, STATUS_QOS
from nv_bridge.to_msg import photon_counts_to_msg
from nv_core import library
from nv_msgs_py.msg import FisherDiagnostics, PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_msgs_py.msg import TemperatureEstimate
from nv_recording import bag
from nv_recording.recorder import message_class
import pytest
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Temperature

#: Topics of the closed loop that the probe watches too: name -> (type, QoS).
WATCHED = {
    '/nv/counts': (PhotonCounts, COUNTS_QOS),
    '/nv/sim/true_temperature': (Temperature, COUNTS_QOS),
    '/nv/estimate': (TemperatureEstimate, RESULTS_QOS),
    '/nv/fisher': (FisherDiagnostics, RESULTS_QOS),
    '/nv/temperature': (Temperature, 10),
    '/nv/program': (PulseProgramMsg, PROGRAM_QOS),
    '/nv/program_status': (ProgramStatus, STATUS_QOS),
}
#: Batches to record (about 5 s of the loop at real time).
BATCHES = 150


def _latest_values(diagnostics, node):
    # The latest /diagnostics key/values of ``node``.
    for array in reversed(diagnostics.messages):
        status = array.status[0]
        if status.name == node:
            return {kv.key: kv.value for kv in status.values}
    return {}


def _recorder_counts(diagnostics):
    # The recorder's latest /diagnostics key/values: {'count /nv/counts': n, ...}.
    return _latest_values(diagnostics, '/nv/nv_recorder')


def _start_loop(ros_processes, ros_probe, bag_dir, *recorder_args):
    """Start recorder, backend, estimator, then the sequencer; return (processes, inboxes)."""
    inboxes = {name: ros_probe.subscribe(t, name, qos) for name, (t, qos) in WATCHED.items()}
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics')
    recorder = ros_processes.start('nv_recording', 'nv-recorder', '-p', f'output:={bag_dir}',
                                   '-p', 'discovery_period_s:=0.1', *recorder_args)
    recorder.wait_for_log('recording /diagnostics')
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p', 'time_scale:=1.0',
                                  '-p', 'seed:=11')
    estimator = ros_processes.start('nv_estimator', 'nv-estimator')
    # The recorder's subscriptions are matched with the backend's and the estimator's
    # publishers (its log), and the estimator listens: every batch from the first is recorded.
    for topic in ('/nv/counts', '/nv/sim/true_temperature', '/nv/program_status',
                  '/nv/estimate', '/nv/fisher', '/nv/temperature'):
        recorder.wait_for_log(f'matched {topic} ')
    estimator.wait_for_log('estimator started')
    ros_probe.spin_until(lambda: ros_probe.node.count_subscribers('/nv/counts') >= 3,
                         what='three subscribers of /nv/counts')
    # 10^4 shots a batch: about 30 batches/s at real time, which the estimator keeps up with.
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'shots:=10000')
    recorder.wait_for_log('recording /nv/program ')
    ros_probe.spin_until(lambda: len(inboxes['/nv/counts']) >= BATCHES, timeout=40.0,
                         what=f'{BATCHES} batches')
    return (recorder, backend, estimator, sequencer), inboxes, diagnostics


def _stop_publishers(ros_probe, processes, inboxes, diagnostics):
    """Stop the backend, let the estimator drain, stop it and the sequencer."""
    recorder, backend, estimator, sequencer = processes
    assert backend.stop(signal.SIGINT) == 0
    # The estimator has dealt with every batch when two of its diagnostics after the
    # backend's stop (1 s apart) count the same batches.
    start = len(diagnostics.messages)

    def settled():
        used = [kv.value for array in diagnostics.messages[start:]
                for kv in array.status[0].values
                if array.status[0].name == '/nv/nv_estimator' and kv.key == 'batches']
        return len(used) >= 2 and used[-1] == used[-2]

    ros_probe.spin_until(settled, timeout=20.0, what="the estimator's batches to settle")
    used = int(_latest_values(diagnostics, '/nv/nv_estimator')['batches'])
    assert estimator.stop(signal.SIGINT) == 0
    assert sequencer.stop(signal.SIGINT) == 0
    # What the publishers report: a batch and a truth per batch_seq (from 0), an estimate
    # per batch the estimator used, and the Fisher and Temperature messages the probe got
    # (every fisher_period_s, temperature_period_s of lab time: fewer than estimates).
    batches = inboxes['/nv/counts'].messages[-1].batch_seq + 1
    expected = {'/nv/counts': batches, '/nv/sim/true_temperature': batches,
                '/nv/estimate': used}

    def recorded_all():
        expected['/nv/fisher'] = len(inboxes['/nv/fisher'].messages)
        expected['/nv/temperature'] = len(inboxes['/nv/temperature'].messages)
        counts = _recorder_counts(diagnostics)
        return all(counts.get(f'count {name}') == str(n) for name, n in expected.items())

    ros_probe.spin_until(recorded_all, timeout=20.0, what="every message in the recorder's "
                         f'diagnostics: {_recorder_counts(diagnostics)}, expected {expected}')
    assert 0 < expected['/nv/fisher'] < used
    assert 0 < expected['/nv/temperature'] < used
    return expected


def _tail(recorded, seen):
    # The probe may have matched a publisher later than the recorder: what it saw is the end
    # of what was recorded, in the same order.
    assert len(recorded) >= len(seen)
    assert recorded[len(recorded) - len(seen):] == seen


def _joined_latched(recorded, seen):
    # The recorder subscribes to /nv/program when discovery shows the sequencer's publisher
    # and the publisher (keep last 1) hands a late joiner only its current program: while
    # the sequencer changes programs every few hundred ms (localisation), the recorder and the
    # probe may each join at a different program. From where each joined, nothing is lost:
    # the program numbers ('<reason>/<n>') run on without a gap to the same last program.
    numbers = [int(program_id.rsplit('/', 1)[1]) for program_id in recorded]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers))), recorded
    assert recorded[-1] == seen[-1]
    overlap = min(len(recorded), len(seen))
    assert recorded[-overlap:] == seen[-overlap:]


def _read_rosbags(bag_dir):
    """Deserialise every message with rosbags' AnyReader on the bag directory."""
    decoded = collections.defaultdict(list)
    with AnyReader([bag_dir]) as reader:
        assert reader.message_count == sum(1 for _ in reader.messages())
        for connection, _, raw in reader.messages(connections=reader.connections):
            decoded[connection.topic].append(reader.deserialize(raw, connection.msgtype))
    return decoded


def _read_rclpy(paths):
    """Deserialise every message's bytes with rclpy and the generated classes."""
    decoded = collections.defaultdict(list)
    for path in paths:
        with open(path, 'rb') as stream:
            reader = make_reader(stream)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                decoded[channel.topic].append(deserialize_message(message.data,
                                                                  message_class(schema.name)))
    return decoded


def _counts(decoded):
    return {topic: len(messages) for topic, messages in decoded.items()}


def _check_readers(bag_dir, paths):
    """Read with the three readers; check they agree message by message; return one."""
    by_mcap, by_rosbags, by_rclpy = (read_finished_mcap(paths), _read_rosbags(bag_dir),
                                     _read_rclpy(paths))
    assert _counts(by_mcap) == _counts(by_rosbags) == _counts(by_rclpy)
    seqs = [[m.batch_seq for m in decoded['/nv/counts']]
            for decoded in (by_mcap, by_rosbags, by_rclpy)]
    assert seqs[0] == seqs[1] == seqs[2]
    means = [[m.mean_k for m in decoded['/nv/estimate']]
             for decoded in (by_mcap, by_rosbags, by_rclpy)]
    assert means[0] == means[1] == means[2]
    return by_rclpy


def test_a_closed_loop_run_is_recorded_and_read_by_three_readers(ros_processes, ros_probe,
                                                                 tmp_path):
    bag_dir = tmp_path / 'run'
    processes, inboxes, diagnostics = _start_loop(ros_processes, ros_probe, bag_dir)
    expected = _stop_publishers(ros_probe, processes, inboxes, diagnostics)
    recorder = processes[0]
    assert recorder.stop(signal.SIGINT) == 0
    assert 'recorded ' in recorder.log()

    metadata = bag.read_metadata(bag_dir)
    assert metadata['version'] == 9 and metadata['storage_identifier'] == 'mcap'
    assert metadata['relative_file_paths'] == ['run_0.mcap']
    paths = bag.mcap_paths(bag_dir)
    assert paths == [bag_dir / 'run_0.mcap']
    decoded = _check_readers(bag_dir, paths)
    counts = _counts(decoded)
    # metadata.yaml counts = the readers' counts = what the probe saw.
    topics = {t['topic_metadata']['name']: t for t in metadata['topics_with_message_count']}
    assert {name: t['message_count'] for name, t in topics.items()} == counts
    assert metadata['message_count'] == sum(counts.values())
    for name, count in expected.items():
        assert counts[name] == count, name
    _joined_latched([m.program_id for m in decoded['/nv/program']],
                    [m.program_id for m in inboxes['/nv/program'].messages])
    _tail([m.program_id for m in decoded['/nv/program_status']],
          [m.program_id for m in inboxes['/nv/program_status'].messages])
    assert counts['/diagnostics'] > 0
    # As the backend numbers them: every batch from 0 on, none lost, as the probe saw them.
    recorded = decoded['/nv/counts']
    assert [m.batch_seq for m in recorded] == list(range(len(recorded)))
    assert len(recorded) >= BATCHES
    _tail([m.batch_seq for m in recorded], [m.batch_seq for m in inboxes['/nv/counts'].messages])
    _tail([m.mean_k for m in decoded['/nv/estimate']],
          [m.mean_k for m in inboxes['/nv/estimate'].messages])
    # Channel metadata: QoS as offered (the program latched, the data transient-local for a
    # late recorder, the ROS default of /diagnostics; DDS discovery does not carry the
    # history depth) and the type hashes.
    for name, durability in (('/nv/program', 'transient_local'),
                             ('/nv/counts', 'transient_local'),
                             ('/nv/estimate', 'transient_local'),
                             ('/diagnostics', 'volatile')):
        offered = topics[name]['topic_metadata']['offered_qos_profiles']
        assert {(q['reliability'], q['durability']) for q in offered} == {
            ('reliable', durability)}, name
    assert all(t['topic_metadata']['type_description_hash'].startswith('RIHS01_')
               for t in topics.values())
    with open(paths[0], 'rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        header = reader.get_header()
        run = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert header.profile == 'ros2'
    assert summary.chunk_indexes and all(c.compression == 'zstd'
                                         for c in summary.chunk_indexes)
    counts_schema = next(s for s in summary.schemas.values()
                         if s.name == 'nv_msgs_py/msg/PhotonCounts')
    text = counts_schema.data.decode()
    for dependency in ('nv_msgs_py/PulseProgram', 'std_msgs/Header', 'builtin_interfaces/Time'):
        assert f'{"=" * 80}\nMSG: {dependency}\n' in text
    # Run metadata: every node's parameters, the seeds, versions; in MCAP and metadata.yaml.
    nv_run = bag.decode_run_metadata(run['nv_run'])
    assert nv_run['parameters']['/nv/nv_sim_backend']['seed'] == 11
    assert nv_run['parameters']['/nv/nv_sim_backend']['time_scale'] == 1.0
    assert {'/nv/nv_estimator', '/nv/nv_sequencer', '/nv/nv_recorder'} <= set(
        nv_run['parameters'])
    assert nv_run['seeds']['/nv/nv_sim_backend/seed'] == 11
    assert nv_run['versions']['nv_core'] and nv_run['versions']['mcap'] == '1.6.0'
    assert json.loads(metadata['custom_data']['parameters']) == nv_run['parameters']
    assert 'rosbag2' in run and 'serialized_metadata' in run['rosbag2']
    # The ROS-free replay re-runs the estimator core over the recorded counts with the
    # recorded settings and reproduces the live estimates (same core code).
    replay = subprocess.run([sys.executable, '-m', 'nv_recording.replay', 'estimate',
                             str(bag_dir), '--quiet'], capture_output=True, text=True,
                            timeout=300)
    assert replay.returncode == 0, replay.stderr
    result = json.loads(replay.stdout)
    comparison = result['comparison']
    assert comparison['matched'] == comparison['recorded'] > 0
    assert comparison['max_abs_diff_mean_k'] <= 1e-9
    assert comparison['max_abs_diff_std_k'] <= 1e-9
    report = subprocess.run([sys.executable, '-m', 'nv_recording.replay', 'report',
                             str(bag_dir), '--out', str(tmp_path / 'report'), '--quiet'],
                            capture_output=True, text=True, timeout=300)
    assert report.returncode == 0, report.stderr
    assert (tmp_path / 'report' / 'summary.md').is_file()
    assert (tmp_path / 'report' / 'estimate.png').is_file()


def test_a_killed_recorder_leaves_a_readable_file_that_repair_completes(
        ros_processes, ros_probe, tmp_path):
    bag_dir = tmp_path / 'killed'
    processes, inboxes, diagnostics = _start_loop(
        ros_processes, ros_probe, bag_dir, '-p', 'flush_period_s:=0.2')
    recorder = processes[0]
    # Two diagnostics of the recorder apart: by the second, the flush timer (0.2 s) has
    # written every message the first one counted.
    ros_probe.spin_until(lambda: 'count /nv/counts' in _recorder_counts(diagnostics),
                         what="the recorder's diagnostics")
    first = int(_recorder_counts(diagnostics)['count /nv/counts'])
    ros_probe.spin_until(
        lambda: int(_recorder_counts(diagnostics)['count /nv/counts']) > first,
        what="the recorder's next diagnostics")
    recorder.stop(signal.SIGKILL)
    assert not (bag_dir / 'metadata.yaml').exists()
    path = bag_dir / 'killed_0.mcap'

    # The stream reader reads to the last complete chunk; every message there decodes.
    streamed = stream_read_mcap(path)
    assert streamed.error is not None            # no footer: the file was not finished
    schemas, channels, messages = streamed.schemas, streamed.channels, streamed.messages
    decoded = iter(m for topic, msgs in streamed.decoded().items() for m in msgs
                   if topic == '/nv/counts')
    seqs = []
    for message in messages:
        channel = channels[message.channel_id]
        schema = schemas[channel.schema_id]
        again = deserialize_message(message.data, message_class(schema.name))
        if channel.topic == '/nv/counts':
            msg = next(decoded)
            seqs.append(msg.batch_seq)
            assert again.batch_seq == msg.batch_seq
    assert seqs == list(range(len(seqs))) and len(seqs) >= first

    report = bag.repair(bag_dir)
    assert report['files'][0]['repaired'] and report['files'][0]['messages'] == len(messages)
    assert (bag_dir / 'killed_0.mcap.unfinished').is_file()
    metadata = bag.read_metadata(bag_dir)
    assert metadata['message_count'] == len(messages)
    decoded = _check_readers(bag_dir, bag.mcap_paths(bag_dir))
    assert sum(_counts(decoded).values()) == len(messages)
    assert [m.batch_seq for m in decoded['/nv/counts']] == seqs
    assert {t['topic_metadata']['name']: t['message_count']
            for t in metadata['topics_with_message_count']} == _counts(decoded)
    # The run metadata survived the kill (it is written as soon as it changes).
    parameters = json.loads(metadata['custom_data']['parameters'])
    assert parameters['/nv/nv_sim_backend']['seed'] == 11


def test_split_by_size_gives_several_files_read_as_one_bag(ros_processes, ros_probe,
                                                           tmp_path):
    bag_dir = tmp_path / 'split'
    processes, inboxes, diagnostics = _start_loop(
        ros_processes, ros_probe, bag_dir, '-p', 'split_size_bytes:=20000', '-p',
        'chunk_size_bytes:=4096')
    _stop_publishers(ros_probe, processes, inboxes, diagnostics)
    assert processes[0].stop(signal.SIGTERM) == 0        # SIGTERM finishes the bag too
    paths = bag.mcap_paths(bag_dir)
    assert len(paths) >= 2
    assert [p.name for p in paths] == [f'split_{i}.mcap' for i in range(len(paths))]
    decoded = _check_readers(bag_dir, paths)
    recorded = decoded['/nv/counts']
    assert [m.batch_seq for m in recorded] == list(range(
        inboxes['/nv/counts'].messages[-1].batch_seq + 1))
    metadata = bag.read_metadata(bag_dir)
    assert sum(f['message_count'] for f in metadata['files']) == metadata['message_count']
    assert metadata['message_count'] == sum(_counts(decoded).values())


def test_split_by_duration_gives_files_of_bounded_span(ros_processes, ros_probe, tmp_path):
    # Once the first message of a new file took the previous file's start time: every later
    # message then opened a file of its own.
    bag_dir = tmp_path / 'timed'
    processes, inboxes, diagnostics = _start_loop(
        ros_processes, ros_probe, bag_dir, '-p', 'split_duration_s:=1.0')
    _stop_publishers(ros_probe, processes, inboxes, diagnostics)
    assert processes[0].stop(signal.SIGINT) == 0
    paths = bag.mcap_paths(bag_dir)
    metadata = bag.read_metadata(bag_dir)
    assert 3 <= len(paths) <= 30, metadata['files']    # ~5-10 s recorded, a file per second
    # The rule, file by file in written order: every message of a file arrived less than the
    # split after the file's first written message, and the next file's first arrived the split
    # or more after it. (A file's span in metadata.yaml, newest minus oldest log time, can pass
    # the split by the reception times of two topics taken out of order: not the rule.)
    firsts = []
    for path in paths:
        with open(path, 'rb') as stream:
            times = [message.log_time for _, _, message
                     in make_reader(stream).iter_messages(log_time_order=False)]
        assert times and max(times) - times[0] < 1_000_000_000, (path.name, times[0], max(times))
        firsts.append(times[0])
    assert all(b - a >= 1_000_000_000 for a, b in zip(firsts, firsts[1:])), firsts
    assert sum(entry['message_count'] for entry in metadata['files'][:-1]) > 10 * len(paths[:-1])
    decoded = _check_readers(bag_dir, paths)
    recorded = decoded['/nv/counts']
    assert [m.batch_seq for m in recorded] == list(range(
        inboxes['/nv/counts'].messages[-1].batch_seq + 1))


#: Batches of the synthetic feed of the compression test.
FEED_BATCHES = 60


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_other_compressions_are_read_by_the_three_readers(ros_processes, ros_probe, tmp_path,
                                                          compression):
    # A short feed of varied batches (random histograms of one program) straight from the
    # probe: the chunks are written with the asked compression and every reader reads them.
    bag_dir = tmp_path / compression
    diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics')
    publisher = ros_probe.publisher(PhotonCounts, '/nv/counts', COUNTS_QOS)
    recorder = ros_processes.start('nv_recording', 'nv-recorder', '-p', f'output:={bag_dir}',
                                   '-p', 'discovery_period_s:=0.1', '-p',
                                   f'compression:={compression}', '-p', 'chunk_size_bytes:=4096')
    recorder.wait_for_log('matched /nv/counts ')
    ros_probe.wait_for_subscribers(publisher)
    program = library.build_program('ramsey', interrogation_time_s=1e-6, shots=1000)
    rng = np.random.default_rng(4)
    sent = []
    for seq in range(FEED_BATCHES):
        hist = rng.multinomial(1000, [0.96, 0.035, 0.005])
        msg = photon_counts_to_msg(program, hist, batch_seq=seq, backend_instance_id='feed',
                                   lab_time_start_s=seq * 0.01,
                                   lab_time_end_s=(seq + 1) * 0.01)
        publisher.publish(msg)
        sent.append(list(msg.count_histogram))
    ros_probe.spin_until(
        lambda: _recorder_counts(diagnostics).get('count /nv/counts') == str(FEED_BATCHES),
        what=f'{FEED_BATCHES} batches recorded: {_recorder_counts(diagnostics)}')
    assert recorder.stop(signal.SIGINT) == 0
    paths = bag.mcap_paths(bag_dir)
    with open(paths[0], 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert len(summary.chunk_indexes) >= 2                 # several chunks of 4 KiB
    assert {c.compression for c in summary.chunk_indexes} == {
        '' if compression == 'none' else compression}
    decoded = _check_readers(bag_dir, paths)
    assert [list(m.count_histogram) for m in decoded['/nv/counts']] == sent
    metadata = bag.read_metadata(bag_dir)
    topics = {t['topic_metadata']['name']: t['message_count']
              for t in metadata['topics_with_message_count']}
    # Every topic recorded is listed, with the messages the readers decoded (a topic that was
    # subscribed but got none, e.g. /diagnostics on a starved machine, with 0).
    counts = _counts(decoded)
    assert topics == {topic: counts.get(topic, 0) for topic in topics}
    assert {topic for topic, n in counts.items() if n} <= set(topics)
    assert topics['/nv/counts'] == FEED_BATCHES
