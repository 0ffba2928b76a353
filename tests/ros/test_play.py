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
The ``play`` executable as a real process: a recording fed back to a live estimator.

Each test writes a small bag in the rosbag2 layout itself: the messages are encoded from
dicts to CDR by ``mcap_ros2``'s writer (its own encoder, independent of rclpy), then written
with ``mcap``'s writer on channels that carry rosbag2's metadata (``offered_qos_profiles``,
``topic_type_hash``), next to a ``metadata.yaml``. The counts are the simulated sensor's
(``nv_core.simulation.SimulatedSensor`` at 305 K), the program embedded, as the backend sends
them; the log times are irregular (50 ms +- 10 ms apart). Waits have timeouts.
"""

import io
import signal
import statistics
import time

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer
import numpy as np
from nv_bridge.from_msg import photon_counts_from_msg
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS, RESULTS_QOS
from nv_bridge.to_msg import photon_counts_to_msg, program_to_msg
from nv_core.analysis import optimize_readout_phase
from nv_core.programs import ramsey
from nv_core.simulation import SimulatedSensor
from nv_core.simulation.trajectories import ConstantTrajectory
from nv_estimator.estimator_node import build_filter, PARAMETERS, ZERO_CELSIUS_K
from nv_msgs_py.msg import PhotonCounts, TemperatureEstimate
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_recording import bag
from nv_recording.play import parse_topics, playback_qos
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from sensor_msgs.msg import Temperature

TRUE_K = 305.0
PRIOR_K = (303.5, 306.5)
SHOTS = 10_000
BATCHES = 40
#: Mean spacing and jitter of the recorded log times [s].
SPACING_S = 0.05
JITTER_S = 0.01
#: Log time of the first message of the recording [ns since the epoch].
START_NS = 1_767_225_600_000_000_000
NS = 1_000_000_000
PLAY_TIMEOUT_S = 30.0

COUNTS = '/nv/counts'
PROGRAM = '/nv/program'
TRUTH = '/nv/sim/true_temperature'
QOS = {
    COUNTS: bag.qos_dict(depth=100),
    PROGRAM: bag.qos_dict(depth=1, durability='transient_local'),
    TRUTH: bag.qos_dict(depth=100),
}
TYPES = {COUNTS: 'nv_msgs_py/msg/PhotonCounts', PROGRAM: 'nv_msgs_py/msg/PulseProgram',
         TRUTH: 'sensor_msgs/msg/Temperature'}


def message_to_dict(msg):
    """Return a ROS message as nested plain values (what mcap_ros2's writer encodes)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: message_to_dict(getattr(msg, name))
                for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or type(msg).__name__ in ('array', 'ndarray'):
        return [message_to_dict(v) for v in msg]
    return msg


class Recording:
    """A bag written by the test: its directory and the messages as recorded."""

    def __init__(self, bag_dir, seed: int = 11) -> None:
        self.bag_dir = bag_dir
        self.program = optimize_readout_phase(ramsey(1e-7, 0.0, shots=SHOTS)).program
        sensor = SimulatedSensor(ConstantTrajectory(TRUE_K), np.random.default_rng(seed))
        sensor.arm(self.program)
        jitter = np.random.default_rng(seed + 1).uniform(-JITTER_S, JITTER_S, BATCHES)
        program_msg = program_to_msg(self.program, program_id='test/ramsey-0.1us')
        program_msg.header.frame_id = 'nv'
        #: (topic, log_time_ns, message) in log-time order.
        self.messages = [(PROGRAM, START_NS, program_msg)]
        self.counts = []
        for i in range(BATCHES):
            batch = sensor.run()
            counts = photon_counts_to_msg(
                self.program, batch.histogram, batch_seq=batch.batch_seq,
                backend_instance_id='test-recording', lab_time_start_s=batch.lab_start_s,
                lab_time_end_s=batch.lab_end_s, program_id='test/ramsey-0.1us')
            counts.header.frame_id = 'nv'
            log_ns = START_NS + int(round(((i + 1) * SPACING_S + jitter[i]) * NS))
            counts.header.stamp.sec, counts.header.stamp.nanosec = divmod(log_ns, NS)
            truth = Temperature(temperature=batch.true_temperature_k - ZERO_CELSIUS_K)
            truth.header.frame_id = 'nv'
            self.messages += [(COUNTS, log_ns, counts), (TRUTH, log_ns + 1000, truth)]
            self.counts.append((log_ns, counts))
        self.data = self._write()

    def _encode(self):
        # dict -> CDR with mcap_ros2's encoder (an MCAP in memory, read back).
        buffer = io.BytesIO()
        writer = Ros2Writer(buffer)
        schemas = {topic: writer.register_msgdef(TYPES[topic], bag.message_definition(
            TYPES[topic])) for topic in TYPES}
        for topic, log_ns, msg in self.messages:
            writer.write_message(topic, schemas[topic], message_to_dict(msg),
                                 log_time=log_ns)
        writer.finish()
        buffer.seek(0)
        return [(channel.topic, message.log_time, message.data)
                for _, channel, message in make_reader(buffer).iter_messages(
                    log_time_order=True)], schemas

    def _write(self):
        encoded, schemas = self._encode()
        self.bag_dir.mkdir()
        path = self.bag_dir / bag.split_file_name(self.bag_dir, 0)
        with open(path, 'wb') as stream:
            writer = McapWriter(stream, chunk_size=64 * 1024,
                                compression=CompressionType.ZSTD)
            writer.start(profile=bag.PROFILE, library='nv-test')
            channels = {}
            for topic, schema in schemas.items():
                schema_id = writer.register_schema(schema.name, bag.SCHEMA_ENCODING,
                                                   schema.data)
                channels[topic] = writer.register_channel(
                    topic, bag.MESSAGE_ENCODING, schema_id,
                    bag.channel_metadata([QOS[topic]], bag.type_description_hash(
                        TYPES[topic])))
            for sequence, (topic, log_ns, data) in enumerate(encoded):
                writer.add_message(channels[topic], log_time=log_ns, data=data,
                                   publish_time=log_ns, sequence=sequence)
            writer.finish()
        last = encoded[-1][1]
        counts = {t: sum(1 for m in encoded if m[0] == t) for t in TYPES}
        bag.write_metadata(
            self.bag_dir,
            [{'path': path.name, 'starting_time_ns': START_NS,
              'duration_ns': last - START_NS, 'message_count': len(encoded)}],
            [{'name': t, 'type': TYPES[t], 'message_count': counts[t],
              'offered_qos_profiles': [QOS[t]]} for t in TYPES],
            START_NS, last - START_NS)
        return encoded

    def cdr(self, topic):
        """Return ``[(log_time_ns, bytes)]`` of ``topic`` as recorded."""
        return [(log_ns, data) for t, log_ns, data in self.data if t == topic]


@pytest.fixture
def recording(tmp_path):
    return Recording(tmp_path / 'run')


def _start_play(ros_processes, recording, *args):
    return ros_processes.start('nv_recording', 'nv-bag-play', '-p', f'bag:={recording.bag_dir}',
                               *args, name='play')


def _wait_exit(process, timeout=PLAY_TIMEOUT_S):
    process.popen.wait(timeout=timeout)
    return process.returncode


class Arrivals:
    """Serialized messages received by the probe, each with the probe's monotonic time."""

    def __init__(self, probe, msg_type, topic, qos) -> None:
        self.items = []
        self.sub = probe.node.create_subscription(msg_type, topic, self._on_msg, qos, raw=True)

    def _on_msg(self, data) -> None:
        self.items.append((time.monotonic(), bytes(data)))

    def __len__(self) -> int:
        return len(self.items)


# ---------------------------------------------------------------------------- unit checks
@pytest.mark.parametrize('profile, expected', [
    pytest.param(bag.qos_dict(depth=1, durability='transient_local'),
                 (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 1),
                 id='version-9-names-latched'),
    pytest.param({'history': 1, 'depth': 100, 'reliability': 2, 'durability': 2},
                 (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, 100),
                 id='version-8-integers'),
])
def test_playback_qos_reads_the_recorded_profile(profile, expected):
    qos = playback_qos([profile])
    assert (qos.reliability, qos.durability, qos.depth) == expected
    assert qos.history == HistoryPolicy.KEEP_LAST


def test_playback_qos_of_disagreeing_publishers_is_the_compatible_one():
    qos = playback_qos([bag.qos_dict(depth=5, durability='transient_local'),
                        bag.qos_dict(depth=20, reliability='best_effort')])
    assert (qos.reliability, qos.durability, qos.depth) == (
        ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, 20)


def test_playback_qos_without_a_recorded_profile_is_the_ros_default():
    qos = playback_qos([])
    assert (qos.reliability, qos.durability, qos.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10)


def test_parse_topics_accepts_commas_and_spaces():
    assert parse_topics(' /nv/counts,/nv/program  /diagnostics,') == [
        '/nv/counts', '/nv/program', '/diagnostics']


# ---------------------------------------------------------------------------- processes
def test_a_played_recording_feeds_a_live_estimator(ros_processes, ros_probe, recording):
    estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
    programs = ros_probe.subscribe(PulseProgramMsg, PROGRAM, PROGRAM_QOS)
    estimator = ros_processes.start('nv_estimator', 'nv-estimator',
                                    '-p', f'prior_low_k:={PRIOR_K[0]}',
                                    '-p', f'prior_high_k:={PRIOR_K[1]}', name='estimator')
    estimator.wait_for_log('estimator started')
    ros_probe.wait_for_publishers('/nv/estimate')
    play = _start_play(ros_processes, recording, '-p', 'rate:=0.0',
                       '-p', f'topics:={COUNTS}', '-p', 'wait_for_subscribers:=1')
    received = ros_probe.wait_for_messages(estimates, BATCHES, timeout=PLAY_TIMEOUT_S,
                                           what='estimates of the played batches')
    assert _wait_exit(play) == 0, play.log()
    assert f'{COUNTS} {BATCHES}' in play.log()

    values = {name: spec.default for name, spec in PARAMETERS.items()}
    values.update(prior_low_k=PRIOR_K[0], prior_high_k=PRIOR_K[1])
    reference = build_filter(values)
    expected = []
    for _, msg in recording.counts:
        batch = photon_counts_from_msg(msg)
        reference.update(batch.program, batch.histogram, lab_time_end_s=msg.lab_time_end_s,
                         lab_span_s=msg.lab_time_end_s - msg.lab_time_start_s)
        expected.append(reference.summary())
    assert len(received) == BATCHES
    assert [e.shots_used for e in received] == [s.shots_used for s in expected]
    for field in ('mean_k', 'std_k', 'credible_low_k', 'credible_high_k'):
        np.testing.assert_allclose([getattr(e, field) for e in received],
                                   [getattr(s, field) for s in expected], rtol=1e-12,
                                   err_msg=field)
    last = received[-1]
    assert last.credible_low_k <= TRUE_K <= last.credible_high_k
    assert last.shots_used == BATCHES * SHOTS
    # Only the chosen topic was played: the latched program was not.
    assert len(programs) == 0


# Serial: a wall-clock pace of 5 ms per message at rate 10, on a machine the parallel tests
# load (CI of 73ba64a: the probe, busy when the first batches came, saw them 24 ms late).
@pytest.mark.serial
@pytest.mark.parametrize('rate', [pytest.param(1.0, id='rate-1'),
                                  pytest.param(10.0, id='rate-10')])
def test_play_follows_the_recorded_pace(ros_processes, ros_probe, recording, rate):
    counts = Arrivals(ros_probe, PhotonCounts, COUNTS, COUNTS_QOS)
    truth = Arrivals(ros_probe, Temperature, TRUTH, COUNTS_QOS)
    program = Arrivals(ros_probe, PulseProgramMsg, PROGRAM, PROGRAM_QOS)
    play = _start_play(ros_processes, recording, '-p', f'rate:={rate}',
                       '-p', 'wait_for_subscribers:=1')
    ros_probe.spin_until(lambda: len(counts) >= BATCHES and len(truth) >= BATCHES,
                         timeout=PLAY_TIMEOUT_S, what='every played batch')
    assert _wait_exit(play) == 0, play.log()

    # The recorded bytes, as recorded (no re-encoding), in order, on every topic.
    assert [data for _, data in counts.items] == [d for _, d in recording.cdr(COUNTS)]
    assert [data for _, data in truth.items] == [d for _, d in recording.cdr(TRUTH)]
    assert [data for _, data in program.items] == [d for _, d in recording.cdr(PROGRAM)]
    # The pace: arrival offsets against the log-time offsets / rate (probe's clock), less
    # their median latency (a probe busy when the first batches came delays those, not the
    # pace: measured against the first arrival alone, such a start shifted every later one).
    log_s = np.array([log_ns for log_ns, _ in recording.cdr(COUNTS)], dtype=float) / NS
    expected = (log_s - log_s[0]) / rate
    arrived = np.array([t for t, _ in counts.items])
    arrived -= arrived[0]
    lateness = arrived - expected
    deviation = np.abs(lateness - np.median(lateness))
    assert statistics.median(deviation) < 0.02, deviation
    assert deviation.max() < 0.08, deviation
    span = expected[-1]
    assert abs(arrived[-1] - span) < 0.05 * span + 0.03, (arrived[-1], span)
    # The program (log time 0) came first, one recorded spacing / rate before batch 0.
    lead = counts.items[0][0] - program.items[0][0]
    assert abs(lead - (log_s[0] - START_NS / NS) / rate) < 0.05


def test_a_start_offset_skips_the_start_but_keeps_the_latched_program(
        ros_processes, ros_probe, recording):
    offset_s = 1.0
    counts = Arrivals(ros_probe, PhotonCounts, COUNTS, COUNTS_QOS)
    program = Arrivals(ros_probe, PulseProgramMsg, PROGRAM, PROGRAM_QOS)
    recorded = [(log_ns, data) for log_ns, data in recording.cdr(COUNTS)
                if log_ns - START_NS >= offset_s * NS]
    assert 0 < len(recorded) < BATCHES
    play = _start_play(ros_processes, recording, '-p', 'rate:=0.0',
                       '-p', f'start_offset_s:={offset_s}',
                       '-p', f'topics:={PROGRAM},{COUNTS}', '-p', 'wait_for_subscribers:=1')
    ros_probe.spin_until(lambda: len(counts) >= len(recorded) and len(program) >= 1,
                         timeout=PLAY_TIMEOUT_S, what='the batches after the offset')
    assert _wait_exit(play) == 0, play.log()
    assert [data for _, data in counts.items] == [data for _, data in recorded]
    assert [data for _, data in program.items] == [d for _, d in recording.cdr(PROGRAM)]


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM],
                         ids=['SIGINT', 'SIGTERM'])
def test_loop_plays_the_recording_again_until_a_signal(ros_processes, ros_probe, recording,
                                                       stop_signal):
    counts = Arrivals(ros_probe, PhotonCounts, COUNTS, COUNTS_QOS)
    play = _start_play(ros_processes, recording, '-p', 'rate:=10.0', '-p', 'loop:=true',
                       '-p', f'topics:={COUNTS}', '-p', 'wait_for_subscribers:=1')
    ros_probe.spin_until(lambda: len(counts) >= 2 * BATCHES + 1, timeout=PLAY_TIMEOUT_S,
                         what='a second pass of the recording')
    recorded = [data for _, data in recording.cdr(COUNTS)]
    assert [data for _, data in counts.items[:2 * BATCHES]] == recorded + recorded
    assert play.returncode is None
    assert play.stop(stop_signal) == 0
    assert 'play stopped' in play.log()
    assert 'shutting down' in play.log()


def test_a_missing_bag_exits_with_code_2(ros_processes, tmp_path):
    play = ros_processes.start('nv_recording', 'nv-bag-play', '-p', f'bag:={tmp_path / "none"}',
                               name='play')
    assert _wait_exit(play) == 2
    assert 'no such file or directory' in play.log()
