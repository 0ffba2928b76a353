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
A recording written without ROS, for the ROS-free replay tests.

:func:`write_bag` writes a bag in the rosbag2 layout (``metadata.yaml`` + ``<name>_0.mcap``,
profile ``ros2``, ``ros2msg`` schemas with their dependencies from
:func:`nv_recording.bag.message_definition`, channels with their QoS metadata, zstd chunks)
with ``mcap.writer.Writer`` and the CDR encoder of ``mcap_ros2`` (dict -> CDR). Its content
is what the suite's nodes publish in a run: the sequencer's programs (a program change half
way), the backend's ``program_status``, ``counts`` (``SimulatedSensor``, seeded) and
``sim/true_temperature`` (a ramp), and the estimator's ``estimate``, ``temperature``,
``fisher`` and ``/diagnostics``, computed here as the estimator node does
(``TemperatureFilter.update(program, histogram, lab_time_end_s=, lab_span_s=)`` per batch, a
publication at ``publish_period_s`` of lab time), with settings different from the node's
defaults, stated in the run metadata (``nv_run`` record and ``custom_data``). One batch is
missing from the counts (a gap: the estimator never saw it, the truth is there).
"""

import dataclasses
from pathlib import Path
import shutil
import sys
import types
from typing import Any, Dict, List, Optional

from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic
import numpy as np
from nv_core import library
from nv_core.closed_loop import retune_program
from nv_core.inference import TemperatureFilter
from nv_core.inference.diagnostics import fisher_diagnostics, fisher_record
from nv_core.programs import ramsey
from nv_core.simulation import BackendLimits, RampTrajectory, SimulatedSensor
from nv_recording import bag
import pytest

ROOT = Path(__file__).resolve().parents[2]
MSG_DIR = ROOT / 'ros_ws' / 'src' / 'nv_msgs_py' / 'msg'
ZERO_CELSIUS_K = 273.15
START_NS = 1_767_000_000 * 10 ** 9
#: The estimator's settings of the recorded run (not the node's defaults).
ESTIMATOR = {'prior_low_k': 304.9, 'prior_high_k': 305.1, 'grid_points': 512,
             'drift_k2_per_s': 2e-4, 'credible_level': 0.9, 'jump_batches': 3,
             'jump_scan_s': 1.5, 'publish_period_s': 0.012, 'fisher_period_s': 0.05}
BATCHES_PER_PROGRAM = 30
SHOTS = 2000
LOST_BATCH = 17          # batch_seq missing from the counts (a gap)
RAMP = (304.99, 0.05)    # true temperature [K] at lab time 0, ramp [K/s]
TYPES = {
    'program': 'nv_msgs_py/msg/PulseProgram',
    'program_status': 'nv_msgs_py/msg/ProgramStatus',
    'counts': 'nv_msgs_py/msg/PhotonCounts',
    'sim/true_temperature': 'sensor_msgs/msg/Temperature',
    'estimate': 'nv_msgs_py/msg/TemperatureEstimate',
    'temperature': 'sensor_msgs/msg/Temperature',
    'fisher': 'nv_msgs_py/msg/FisherDiagnostics',
}


def header(stamp_ns: int, frame_id: str = 'nv') -> Dict[str, Any]:
    """Return a std_msgs/Header dict."""
    return {'stamp': {'sec': stamp_ns // 10 ** 9, 'nanosec': stamp_ns % 10 ** 9},
            'frame_id': frame_id}


def lab_ns(lab_s: float) -> int:
    """Return lab time [s] as the nodes stamp it [ns]."""
    return int(round(lab_s * 1e9))


def program_msg(program, program_id: str, stamp_ns: int) -> Dict[str, Any]:
    """Return the PulseProgram message dict of an nv_core program."""
    plain = program.to_dict()
    euler = np.asarray(plain.pop('euler_rad'), dtype=float)
    return {'header': header(stamp_ns), 'program_id': program_id,
            'content_hash': program.content_hash(), **plain,
            'alpha_rad': euler[:, 0].tolist(), 'beta_rad': euler[:, 1].tolist(),
            'gamma_rad': euler[:, 2].tolist()}


@dataclasses.dataclass
class RecordedRun:
    """A written bag and what the fixture put into it."""

    path: Path
    estimates: List[Dict[str, Any]]     # as published: stamp_ns + the posterior summary
    fisher: List[Dict[str, Any]]
    truth: List[Dict[str, Any]]         # stamp_ns, temperature_k
    batches: List[Dict[str, Any]]       # the counts written
    programs: List[Any]
    counts: Dict[str, int]              # messages per topic
    estimator: Dict[str, Any] = dataclasses.field(default_factory=lambda: dict(ESTIMATOR))
    lost_batch: int = LOST_BATCH
    ramp: tuple = RAMP


class BagWriter:
    """Dicts -> CDR -> an MCAP file in the rosbag2 layout (schemas, channels with QoS)."""

    def __init__(self, path: Path, share_prefix: Path) -> None:
        self._fh = open(path, 'wb')
        self._writer = Writer(self._fh, chunk_size=16 * 1024,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile=bag.PROFILE, library='nv tests')
        self._prefixes = [share_prefix, Path(sys.prefix)]
        self._channels: Dict[str, Any] = {}
        self._schemas: Dict[str, int] = {}
        self._encoders: Dict[str, Any] = {}
        self.counts: Dict[str, int] = {}
        self.types: Dict[str, str] = {}
        self.first_ns = None
        self.last_ns = None

    def _channel(self, topic: str, type_name: str) -> int:
        if topic not in self._channels:
            if type_name not in self._schemas:
                text = bag.message_definition(type_name, self._prefixes)
                self._schemas[type_name] = self._writer.register_schema(
                    type_name, bag.SCHEMA_ENCODING, text.encode())
                self._encoders[type_name] = serialize_dynamic(type_name, text)[type_name]
            metadata = bag.channel_metadata([bag.qos_dict(depth=100)], bag.type_description_hash(
                type_name, self._prefixes))
            self._channels[topic] = self._writer.register_channel(
                topic, bag.MESSAGE_ENCODING, self._schemas[type_name], metadata)
            self.counts[topic] = 0
            self.types[topic] = type_name
        return self._channels[topic]

    def write(self, topic: str, type_name: str, message: Dict[str, Any], log_ns: int) -> None:
        channel = self._channel(topic, type_name)
        data = self._encoders[type_name](message)
        self._writer.add_message(channel, log_time=log_ns, data=data, publish_time=log_ns,
                                 sequence=self.counts[topic])
        self.counts[topic] += 1
        self.first_ns = log_ns if self.first_ns is None else min(self.first_ns, log_ns)
        self.last_ns = log_ns if self.last_ns is None else max(self.last_ns, log_ns)

    def metadata(self, name: str, data: Dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def finish(self) -> None:
        self._writer.finish()
        self._fh.close()


def run_metadata() -> Dict[str, str]:
    """Return the run metadata of the recorded run (as the recorder writes it)."""
    return bag.run_metadata(
        parameters={'/nv/nv_estimator': dict(ESTIMATOR),
                    '/nv/nv_sim_backend': {'true_temperature_k': RAMP[0],
                                           'ramp_k_per_s': RAMP[1], 'seed': 7}},
        seeds={'/nv/nv_sim_backend': 7}, versions={'nv_core': '0.1.0'}, commit='0' * 40)


def write_bag(bag_dir: Path, share_prefix: Path) -> RecordedRun:
    """Write the recording of the module docstring into ``bag_dir``; return what it holds."""
    bag_dir.mkdir(parents=True)
    mcap_file = bag_dir / bag.split_file_name(bag_dir, 0)
    out = BagWriter(mcap_file, share_prefix)
    meta = run_metadata()
    out.metadata(bag.RUN_METADATA_NAME, meta)   # first: a truncated file still holds it
    programs = [
        library.build_program('ramsey', interrogation_time_s=1e-6, shots=SHOTS,
                              operating_temperature_k=305.0),
        library.build_program('qsp', depth=3, t_over_t2star=0.5, shots=SHOTS,
                              operating_temperature_k=305.0)]
    sensor = SimulatedSensor(RampTrajectory(*RAMP), np.random.default_rng(7))
    filt = TemperatureFilter(
        ESTIMATOR['prior_low_k'], ESTIMATOR['prior_high_k'],
        grid_points=ESTIMATOR['grid_points'], drift_k2_per_s=ESTIMATOR['drift_k2_per_s'],
        credible_level=ESTIMATOR['credible_level'], jump_batches=ESTIMATOR['jump_batches'],
        jump_scan_s=ESTIMATOR['jump_scan_s'])
    wall = START_NS
    estimates, fisher, truth, batches = [], [], [], []
    last_published = last_fisher = None
    last_hash = ''
    for index, program in enumerate(programs):
        program_id = f'target/{index}'
        wall += 5_000_000
        out.write('/nv/program', TYPES['program'], program_msg(program, program_id, wall), wall)
        sensor.arm(program)
        out.write('/nv/program_status', TYPES['program_status'], {
            'header': header(wall), 'program_id': program_id,
            'content_hash': program.content_hash(), 'accepted': True, 'field': '',
            'reason': 'accepted'}, wall + 1000)
        for _ in range(BATCHES_PER_PROGRAM):
            batch = sensor.run()
            wall += 7_000_000
            mid = 0.5 * (batch.lab_start_s + batch.lab_end_s)
            hist = [int(n) for n in batch.histogram]
            counts = {
                'header': header(wall), 'program': program_msg(program, program_id, wall),
                'backend_instance_id': 'backend-1', 'batch_seq': batch.batch_seq,
                'shots': batch.shots, 'count_histogram': hist,
                'total_photons': int(np.dot(np.arange(len(hist)), hist)),
                'lab_time_start_s': batch.lab_start_s, 'lab_time_end_s': batch.lab_end_s}
            if batch.batch_seq != LOST_BATCH:
                out.write('/nv/counts', TYPES['counts'], counts, wall)
                batches.append(counts)
            true_c = batch.true_temperature_k - ZERO_CELSIUS_K
            out.write('/nv/sim/true_temperature', TYPES['sim/true_temperature'],
                      {'header': header(lab_ns(mid)), 'temperature': true_c, 'variance': 0.0},
                      wall + 10)
            truth.append({'stamp_ns': lab_ns(mid), 'temperature_k': batch.true_temperature_k})
            if batch.batch_seq == LOST_BATCH:
                continue
            # The estimator node: update, then publish when due (lab-time period).
            end = float(batch.lab_end_s)
            filt.update(program, np.asarray(hist), lab_time_end_s=end,
                        lab_span_s=end - float(batch.lab_start_s))
            if last_published is not None and end - last_published < ESTIMATOR[
                    'publish_period_s']:
                continue
            last_published = end
            summary = filt.summary()
            stamp = lab_ns(end)
            log = wall + 500_000
            fields = {k: getattr(summary, k) for k in (
                'mean_k', 'std_k', 'mode_k', 'modes', 'main_mode_probability',
                'credible_level', 'credible_low_k', 'credible_high_k', 'shots_used',
                'lab_time_used_s', 'content_hash')}
            out.write('/nv/estimate', TYPES['estimate'], {'header': header(stamp), **fields},
                      log)
            out.write('/nv/temperature', TYPES['temperature'], {
                'header': header(stamp), 'temperature': summary.mean_k - ZERO_CELSIUS_K,
                'variance': summary.std_k ** 2}, log + 10)
            estimates.append({'stamp_ns': stamp, **fields})
            # The Fisher diagnostics: every fisher_period_s of lab time, and with each new
            # program (the same rule, written out: first, period reached, program changed).
            if (last_fisher is None or end - last_fisher >= ESTIMATOR['fisher_period_s']
                    or program.content_hash() != last_hash):
                last_fisher, last_hash = end, program.content_hash()
                record = fisher_record(fisher_diagnostics(program, summary.mean_k), summary)
                out.write('/nv/fisher', TYPES['fisher'], {'header': header(stamp), **record},
                          log + 20)
                fisher.append({'stamp_ns': stamp, **record})
            if len(estimates) % 10 == 1:
                out.write('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', {
                    'header': header(log), 'status': [{
                        'level': 0, 'name': 'nv_estimator', 'hardware_id': 'nv',
                        'message': f'{len(estimates)} estimates',
                        'values': [{'key': 'efficiency', 'value': str(record['efficiency'])}],
                    }]}, log + 30)
    out.finish()
    topics = [{'name': name, 'type': out.types[name], 'message_count': n,
               'offered_qos_profiles': [bag.qos_dict(depth=100)]}
              for name, n in sorted(out.counts.items())]
    bag.write_metadata(bag_dir, [{'path': mcap_file.name, 'starting_time_ns': out.first_ns,
                                  'duration_ns': out.last_ns - out.first_ns,
                                  'message_count': sum(out.counts.values())}],
                       topics, out.first_ns, out.last_ns - out.first_ns, meta)
    return RecordedRun(bag_dir, estimates, fisher, truth, batches, programs, dict(out.counts))


def write_long_bag(bag_dir: Path, share_prefix: Path, batches: int, *, truth_every: int = 1,
                   restart_at: Optional[int] = None,
                   truths: Optional[List[float]] = None) -> int:
    """
    Write a bag of ``batches`` batches fast (no filter): counts, truth and an estimate each.

    The estimates are stand-ins (not the filter's): for measuring what the replay keeps in
    memory per message. Returns the number of messages. ``truth_every``: the truth of every
    n-th batch only (a backend's ``truth_period_s``); ``restart_at``: from that batch on, a
    restarted backend (a new instance, its lab clock and ``batch_seq`` from 0 again);
    ``truths``: a list that receives each batch's own truth [K].
    """
    bag_dir.mkdir(parents=True)
    mcap_file = bag_dir / bag.split_file_name(bag_dir, 0)
    out = BagWriter(mcap_file, share_prefix)
    out.metadata(bag.RUN_METADATA_NAME, run_metadata())
    program = library.build_program('qsp', depth=3, t_over_t2star=0.5, shots=SHOTS,
                                    operating_temperature_k=305.0)
    sensor = SimulatedSensor(RampTrajectory(*RAMP), np.random.default_rng(3))
    sensor.arm(program)
    wall = START_NS
    instance = 'backend-1'
    for index in range(batches):
        if index == restart_at:
            sensor = SimulatedSensor(RampTrajectory(*RAMP), np.random.default_rng(4))
            sensor.arm(program)
            instance = 'backend-2'
        batch = sensor.run()
        wall += 3_500_000
        hist = [int(n) for n in batch.histogram]
        if truths is not None:
            truths.append(batch.true_temperature_k)
        out.write('/nv/counts', TYPES['counts'], {
            'header': header(wall), 'program': program_msg(program, 'target/0', wall),
            'backend_instance_id': instance, 'batch_seq': batch.batch_seq,
            'shots': batch.shots, 'count_histogram': hist,
            'total_photons': int(np.dot(np.arange(len(hist)), hist)),
            'lab_time_start_s': batch.lab_start_s, 'lab_time_end_s': batch.lab_end_s}, wall)
        mid = lab_ns(0.5 * (batch.lab_start_s + batch.lab_end_s))
        if index % truth_every == 0:
            out.write('/nv/sim/true_temperature', TYPES['sim/true_temperature'], {
                'header': header(mid), 'variance': 0.0,
                'temperature': batch.true_temperature_k - ZERO_CELSIUS_K}, wall + 10)
        mean = batch.true_temperature_k + 1e-3 * np.sin(batch.batch_seq)
        out.write('/nv/estimate', TYPES['estimate'], {
            'header': header(lab_ns(batch.lab_end_s)), 'mean_k': mean, 'std_k': 0.01,
            'mode_k': mean, 'modes': 1, 'main_mode_probability': 1.0, 'credible_level': 0.95,
            'credible_low_k': mean - 0.02, 'credible_high_k': mean + 0.02,
            'shots_used': SHOTS * (batch.batch_seq + 1),
            'lab_time_used_s': batch.lab_end_s, 'content_hash': program.content_hash()},
            wall + 500_000)
    out.finish()
    return sum(out.counts.values())


def write_loop_bag(bag_dir: Path, share_prefix: Path, lab_s: float, shots: int, *,
                   check_every_s: float, stages: int = 6) -> Dict[str, int]:
    """
    Write a bag of a closed loop's programs over ``lab_s`` of lab time, fast (no filter).

    The loop's shape as the sequencer runs it: ``stages`` localisation stages
    (``stage<k>/<n>``: Ramsey, tau doubling), then the d = 3 QSP target retuned at every batch
    (``retune/<n>``, the working point following a 0.5 mK/s ramp), a check block
    (``check/<n>``: a short-tau Ramsey batch) every ``check_every_s``; stand-in estimates and
    Fisher diagnostics (not the filter's) with every batch. Returns the number of programs of
    each kind.
    """
    bag_dir.mkdir(parents=True)
    out = BagWriter(bag_dir / bag.split_file_name(bag_dir, 0), share_prefix)
    out.metadata(bag.RUN_METADATA_NAME, run_metadata())
    target = library.build_program('qsp', depth=3, t_over_t2star=0.5, shots=shots,
                                   operating_temperature_k=305.0)
    check = ramsey(2e-8, shots=shots, operating_temperature_k=305.0)
    # A program per batch, faster than a backend's 100 programs/s limit (wall time) allows.
    sensor = SimulatedSensor(RampTrajectory(305.0, 5e-4), np.random.default_rng(5),
                             limits=BackendLimits(max_programs_per_s=1e9))
    kinds = {'stage': 0, 'retune': 0, 'check': 0}
    wall, seq, next_check = START_NS, 0, check_every_s
    while sensor.lab_time_s < lab_s:
        now = sensor.lab_time_s
        if seq < stages:
            kind, program = 'stage', ramsey(2e-8 * 2 ** seq, shots=shots,
                                            operating_temperature_k=305.0)
            program_id = f'stage{seq}/{seq}'
        elif now >= next_check:
            kind, program, program_id = 'check', check, f'check/{seq}'
            next_check += check_every_s
        else:
            kind = 'retune'
            program = retune_program(target, 305.0 + 5e-4 * now)
            program_id = f'retune/{seq}'
        kinds[kind] += 1
        sensor.arm(program)
        batch = sensor.run()
        wall += 3_500_000
        hist = [int(n) for n in batch.histogram]
        out.write('/nv/counts', TYPES['counts'], {
            'header': header(wall), 'program': program_msg(program, program_id, wall),
            'backend_instance_id': 'backend-1', 'batch_seq': batch.batch_seq,
            'shots': batch.shots, 'count_histogram': hist,
            'total_photons': int(np.dot(np.arange(len(hist)), hist)),
            'lab_time_start_s': batch.lab_start_s, 'lab_time_end_s': batch.lab_end_s}, wall)
        mid = lab_ns(0.5 * (batch.lab_start_s + batch.lab_end_s))
        out.write('/nv/sim/true_temperature', TYPES['sim/true_temperature'], {
            'header': header(mid), 'variance': 0.0,
            'temperature': batch.true_temperature_k - ZERO_CELSIUS_K}, wall + 10)
        stamp = lab_ns(batch.lab_end_s)
        mean = batch.true_temperature_k + 1e-3 * np.sin(seq)
        std = 0.5 / (1.0 + seq) ** 0.5
        out.write('/nv/estimate', TYPES['estimate'], {
            'header': header(stamp), 'mean_k': mean, 'std_k': std, 'mode_k': mean, 'modes': 1,
            'main_mode_probability': 1.0, 'credible_level': 0.95,
            'credible_low_k': mean - 2 * std, 'credible_high_k': mean + 2 * std,
            'shots_used': shots * (seq + 1), 'lab_time_used_s': batch.lab_end_s,
            'content_hash': program.content_hash()}, wall + 500_000)
        out.write('/nv/fisher', TYPES['fisher'], {
            'header': header(stamp), 'content_hash': program.content_hash(),
            'temperature_k': mean, 'info_binary_per_shot_k2': 1.0,
            'info_photon_per_shot_k2': 1.0, 'info_per_second_k2_s': 2e5 * (1 + 0.1 * np.cos(seq)),
            'info_per_photon_k2': 1.0, 'eta_t_k_sqrt_hz': 2.2e-3 * (1 + 0.05 * np.sin(seq)),
            'duty_cycle': 0.5, 'gain_over_ramsey': 1.05, 'cramer_rao_variance_k2': 0.8 * std ** 2,
            'posterior_variance_k2': std ** 2, 'efficiency': 0.8,
            'shots_used': shots * (seq + 1)}, wall + 600_000)
        seq += 1
    out.finish()
    return kinds


@pytest.fixture(scope='session')
def share_prefix(tmp_path_factory) -> Path:
    """Return a prefix whose share/nv_msgs_py/msg holds the source tree's .msg files."""
    prefix = tmp_path_factory.mktemp('prefix')
    target = prefix / 'share' / 'nv_msgs_py' / 'msg'
    shutil.copytree(MSG_DIR, target)
    return prefix


@pytest.fixture(scope='session')
def recorded(tmp_path_factory, share_prefix) -> RecordedRun:
    """Return a recording written by :func:`write_bag` (once per session; do not modify)."""
    return write_bag(tmp_path_factory.mktemp('bags') / 'run', share_prefix)


@pytest.fixture(scope='session')
def long_recording(tmp_path_factory, share_prefix):
    """Return ``(bag path, messages)`` of :func:`write_long_bag` with 600 batches."""
    path = tmp_path_factory.mktemp('bags') / 'long'
    return path, write_long_bag(path, share_prefix, 600)


@pytest.fixture
def loop_bag_writer():
    """Return :func:`write_loop_bag`."""
    return write_loop_bag


@pytest.fixture
def long_bag_writer():
    """Return :func:`write_long_bag` (for tests writing a bag of their own)."""
    return write_long_bag


@pytest.fixture
def recorded_copy(tmp_path, recorded) -> RecordedRun:
    """Return a private copy of the recording (for tests that change or damage it)."""
    path = tmp_path / recorded.path.name
    shutil.copytree(recorded.path, path)
    return dataclasses.replace(recorded, path=path)


@pytest.fixture(scope='session')
def writing():
    """Return the writer of these recordings and its helpers (for tests that write bags)."""
    return types.SimpleNamespace(BagWriter=BagWriter, header=header, program_msg=program_msg,
                                 START_NS=START_NS, TYPES=TYPES)
