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
Recordings that lose nothing, through real processes: splits, the start, a killed recorder.

``nv-suite`` starts its four nodes together at their defaults (1000-shot batches in real time,
~200 batches/s), the recorder splitting every ``SPLIT_S`` or every 256 kB; the probe watches
the counts and the estimates. The bag must hold every batch from ``batch_seq`` 0 (the backend's
start gate) to the last one the probe saw, every estimate the probe saw, in order, in files of
the split's span or size. A recorder killed in such a run leaves a bag that ``nv-replay``
reads as it is, up to its last complete chunk, with a warning naming ``repair``, and
``repair`` then gives the same. Programs of 100 one-shot publishers (each a participant of its
own that publishes once at once, without waiting for a subscriber, and lives
``ONE_SHOT_LIFE_S``) are all in the bag's ``program`` channel: the recorder announces itself
every 0.1 s (``nv_bridge.discovery``), so that a new participant finds it in that time.
"""

import json
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS, RESULTS_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core import library
from nv_msgs_py.msg import PhotonCounts
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_msgs_py.msg import TemperatureEstimate
from nv_recording import bag
import pytest
import rclpy

#: Batches of each split run (~10 s at the defaults), then SIGINT: the data of several files
#: whatever the machine's pace (a run of a fixed 12 s on a loaded machine once held two files of
#: 64 kB).
SPLIT_RUN_BATCHES = 2000
SPLIT_RUN_TIMEOUT_S = 120.0
#: The split by duration [s] and by size [bytes].
SPLIT_S = 0.3
SPLIT_BYTES = 64 * 1024
#: How long each one-shot publisher lives [s], and how many there are.
ONE_SHOT_LIFE_S = 1.0
ONE_SHOTS = 100
ONE_SHOT_GROUP = 20


def _files(bag_dir):
    """Return [(path, [(topic, log time, decoded)])] of the bag's files, in split order."""
    from mcap_ros2.decoder import DecoderFactory
    out = []
    for path in bag.mcap_paths(bag_dir):
        with open(path, 'rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            out.append((path, [(c.topic, m.log_time, d) for _, c, m, d
                               in reader.iter_decoded_messages(log_time_order=False)]))
    return out


def _run_split(run_suite, ros_probe, tmp_path, split_parameter, *options):
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', COUNTS_QOS)
    estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
    record = tmp_path / 'rec'
    run = run_suite('--record', str(record), '--param', f'recorder:{split_parameter}',
                    *options)
    ros_probe.spin_until(lambda: len(counts) >= SPLIT_RUN_BATCHES or run.popen.poll() is not None,
                         timeout=SPLIT_RUN_TIMEOUT_S, what=f'{SPLIT_RUN_BATCHES} batches')
    assert run.stop(signal.SIGINT) == 0, run.log()
    assert 'start gate open' in run.log()
    files = _files(record / 'nv')
    messages = [m for _, content in files for m in content]
    recorded = [d for topic, _, d in messages if topic == '/nv/counts']
    # Every batch from 0 to the last the probe saw (the backend stops before the recorder).
    seqs = [m.batch_seq for m in recorded]
    assert len({m.backend_instance_id for m in recorded}) == 1
    assert seqs == list(range(len(seqs))), seqs[:5]
    assert counts.messages and seqs[-1] >= counts.messages[-1].batch_seq
    # Every estimate the probe saw, in the same order.
    keys = [(m.header.stamp.sec, m.header.stamp.nanosec, m.mean_k) for topic, _, m in messages
            if topic == '/nv/estimate']
    seen = [(m.header.stamp.sec, m.header.stamp.nanosec, m.mean_k) for m in estimates.messages]
    assert seen and keys[len(keys) - len(seen):] == seen or set(seen) <= set(keys)
    position = {key: i for i, key in enumerate(keys)}
    assert [position[key] for key in seen] == sorted(position[key] for key in seen)
    return run, files


def test_a_split_by_duration_holds_every_batch_in_files_of_that_span(run_suite, ros_probe,
                                                                     tmp_path):
    _, files = _run_split(run_suite, ros_probe, tmp_path, f'split_duration_s={SPLIT_S}')
    starts = [content[0][1] for _, content in files]
    split_ns = int(SPLIT_S * 1e9)
    # A file starts with its first message, the next once a message is SPLIT_S younger.
    assert all(b - a >= split_ns for a, b in zip(starts, starts[1:]))
    for path, content in files:
        first = content[0][1]
        assert all(t - first < split_ns for _, t, _ in content), path
    # While the batches flow (~200 a second, with their estimates) a file spans SPLIT_S of
    # arrivals: one file per SPLIT_S (the issue: one every ~50 ms on a busy machine). Before
    # the start gate opens only /diagnostics comes (1 a second per node): fewer files.
    data = [content for _, content in files if any(t == '/nv/counts' for t, _, _ in content)]
    first = min(when for topic, when, _ in data[0] if topic == '/nv/counts')
    last = max(when for topic, when, _ in data[-1] if topic == '/nv/counts')
    span_s = (last - first) / 1e9
    assert span_s > 2.0, span_s
    assert abs(len(data) - span_s / SPLIT_S) <= 2, (len(data), span_s)


def test_a_split_by_size_holds_every_batch_in_files_of_that_size(run_suite, ros_probe,
                                                                 tmp_path):
    _, files = _run_split(run_suite, ros_probe, tmp_path, f'split_size_bytes={SPLIT_BYTES}')
    sizes = [path.stat().st_size for path, _ in files]
    assert len(files) >= 3, sizes
    # A file ends with the chunk that took it past the size (chunks of 1 MiB uncompressed,
    # about 80 kB of zstd), then its summary.
    assert all(SPLIT_BYTES <= size < SPLIT_BYTES + 400 * 1024 for size in sizes[:-1]), sizes
    assert sizes[-1] < SPLIT_BYTES + 400 * 1024


def test_a_recorder_in_the_process_of_the_loop_holds_every_batch(run_suite, ros_probe,
                                                                 tmp_path):
    # --compose all: the recorder is a node of the loop's container. At the stop the others
    # leave the executor and flush first, then the recorder drains (nv_bridge.node_runtime):
    # every batch from 0 to the last the probe saw, every estimate, in files of the size.
    run, files = _run_split(run_suite, ros_probe, tmp_path, f'split_size_bytes={SPLIT_BYTES}',
                            '--compose', 'all')
    assert run.pid('nv/recorder+sequencer+sim_backend+estimator')
    assert len(files) >= 3


def _replay(*argv):
    done = subprocess.run([sys.executable, '-m', 'nv_recording.replay', *map(str, argv),
                           '--quiet'], capture_output=True, text=True, timeout=300)
    return done.returncode, done.stdout, done.stderr


def test_a_killed_recorder_leaves_a_bag_the_replay_reads_as_it_is(run_suite, ros_probe,
                                                                  tmp_path):
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', COUNTS_QOS)
    record = tmp_path / 'rec'
    run = run_suite('--record', str(record), '--param', f'recorder:split_duration_s={SPLIT_S}',
                    '--param', 'recorder:flush_period_s=0.2')
    pid = run.pid('nv/recorder')
    ros_probe.spin_until(lambda: len(counts) >= 400, timeout=60.0, what='400 batches')
    subprocess.run(['kill', '-KILL', str(pid)], check=True)
    assert run.wait() == 1                        # a death stops the suite (no --respawn)
    bag_dir = record / 'nv'
    assert not (bag_dir / bag.METADATA_FILE).exists()
    results = {}
    for verb, extra in (('info', ()), ('estimate', ()), ('export', ('--out', tmp_path / 'csv')),
                        ('report', ('--out', tmp_path / 'report'))):
        code, out, err = _replay(verb, bag_dir, *extra)
        assert code == 0, (verb, err)
        assert f'nv-replay repair {bag_dir}' in err, err
        results[verb] = json.loads(out)
    info = results['info']
    assert info['batches'] > 0 and info['warnings']
    with open(tmp_path / 'csv' / 'counts.csv') as fh:
        seqs = [int(line.split(',')[4]) for line in list(fh)[1:]]
    assert seqs == list(range(len(seqs)))         # in order, none missing, from 0
    code, _, err = _replay('repair', bag_dir)
    assert code == 0, err
    code, out, err = _replay('info', bag_dir, '--strict')
    assert code == 0 and err == '', err
    repaired = json.loads(out)
    for key in ('messages', 'batches', 'topics', 'lab_time_s'):
        assert repaired[key] == info[key], key


# Serial: discovery within ONE_SHOT_LIFE_S is what it checks, and on a machine loaded by the
# parallel tests one publisher of 100 was once matched only after its second (CI of 4c44b30).
@pytest.mark.serial
def test_every_program_of_one_shot_publishers_is_recorded(ros_processes, ros_probe, ros_domain,
                                                          tmp_path):
    # Each a participant of its own (as a `ros2 topic pub --once` process), GROUP at a time:
    # it publishes once as soon as it is created, without waiting for the recorder
    # (transient-local, as the sequencer), and lives ONE_SHOT_LIFE_S. The recorder's
    # participant announces itself every 0.1 s: discovery matches each within that life
    # (bench (m2): at most 0.74 s over 100 processes).
    bag_dir = tmp_path / 'rec'
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'closed_loop:=false')
    recorder = ros_processes.start('nv_recording', 'nv-recorder', '-p', f'output:={bag_dir}',
                                   '-p', 'discovery_period_s:=0.1')
    recorder.wait_for_log('discovery: announcing this participant every 0.1 s')
    recorder.wait_for_log('recording /nv/program ')
    program = library.build_program('ramsey', interrogation_time_s=1e-6, shots=1000,
                                    operating_temperature_k=305.0)
    sent = []
    for first in range(0, ONE_SHOTS, ONE_SHOT_GROUP):
        group = []
        for index in range(first, first + ONE_SHOT_GROUP):
            context = rclpy.Context()
            rclpy.init(context=context, domain_id=ros_domain.domain_id)
            node = rclpy.create_node(f'one_shot_{index}', namespace='nv', context=context)
            publisher = node.create_publisher(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
            publisher.publish(program_to_msg(program, program_id=f'one_shot/{index}'))
            sent.append(f'one_shot/{index}')
            group.append((context, node))
        end = time.monotonic() + ONE_SHOT_LIFE_S
        while time.monotonic() < end:
            ros_probe.executor.spin_once(timeout_sec=0.05)
        for context, node in group:
            node.destroy_node()
            rclpy.shutdown(context=context)
    assert sequencer.stop(signal.SIGINT) == 0
    assert recorder.stop(signal.SIGINT) == 0
    recorded = [d.program_id for _, content in _files(bag_dir) for topic, _, d in content
                if topic == '/nv/program']
    assert sorted(p for p in recorded if p.startswith('one_shot/')) == sorted(sent)
    assert len(sent) == ONE_SHOTS
