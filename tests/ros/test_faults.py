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
Faults of the running suite, with real processes: a node killed (or stopped) and restarted.

Each test starts the four nodes of one sensor (recorder, backend and estimator first, the
sequencer once the recorder records their topics, so every message from the first batch on is
in the bag), lets the closed loop lock onto the constant true temperature, injects one fault,
checks that the suite goes on or recovers, then stops the nodes and reads the bag.

The recording proves that nothing published before a fault is missing: the ``batch_seq`` of
the counts of every backend instance runs without a hole (from 0 for the first instance) to
the last batch the probe saw, and every estimate the probe received from an estimator that
was running before the fault is in the bag, in order. An estimator publishes one estimate per
batch (``publish_period_s`` 0), so its estimates, mapped to their batches by their lab-time
stamps, are one run of consecutive ``batch_seq`` per estimator process and backend instance.
Two limits of DDS (volatile, reliable) are allowed for, and only where they apply: a process
started after the fault publishes its first messages before every subscriber may have matched
it (a restarted backend's first batches, a restarted estimator's first estimates can miss the
recorder or the probe), and a message a process was sending when it got SIGKILL can reach
some readers and not others (the killed backend's last batch can miss the estimator; the
recorder can count a message of the killed estimator as lost).
The backend runs batches of 10^6 shots (2.4-4.7 s of lab time) at
``time_scale`` 20, 4-8 batches/s: the loop locks within a few seconds of wall time, and the
estimator keeps up even while the loop localises the fringe (a wide posterior moves its mean
fast, and each new 0.5 K costs the Fisher diagnostics' Ramsey reference ~60-100 ms).
"""

import collections
import signal

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap_read import read_finished_mcap, stream_read_mcap
from nv_bridge.qos import COUNTS_QOS, PROGRAM_QOS, RESULTS_QOS
from nv_msgs_py.msg import PhotonCounts
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from nv_msgs_py.msg import TemperatureEstimate
from nv_recording import bag
import pytest

#: Heavy multi-process runs: alone, after the parallel part (scripts/run_tests.sh).
pytestmark = pytest.mark.serial

#: The sample's constant true temperature [K] (inside the fringe of the d = 3 target's
#: default working point, 305 K; the loop localises it from its ladder first).
TRUE_K = 305.02
TIME_SCALE = 20.0
SHOTS = 1_000_000
#: Seconds of wall time without data before the estimator and the sequencer report silence.
SILENCE_S = 0.5
ESTIMATOR, SEQUENCER, RECORDER = '/nv/nv_estimator', '/nv/nv_sequencer', '/nv/nv_recorder'
#: The suite's topics, and the publisher topics the recorder must match before the loop runs.
RECORDED = ('/nv/counts', '/nv/sim/true_temperature', '/nv/program_status', '/nv/estimate',
            '/nv/fisher', '/nv/temperature')
ESTIMATOR_TOPICS = ('/nv/estimate', '/nv/fisher', '/nv/temperature')


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _lab_ns(lab_s: float) -> int:
    return int(round(lab_s * 1e9))


class Suite:
    """The four nodes of one sensor in the test's domain, and the probe's view of them."""

    def __init__(self, ros_processes, ros_probe, bag_dir) -> None:
        self.processes, self.probe, self.bag_dir = ros_processes, ros_probe, bag_dir
        self.counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', COUNTS_QOS)
        self.estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
        self.programs = ros_probe.subscribe(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
        self.diagnostics = ros_probe.subscribe(DiagnosticArray, '/diagnostics', 100)
        self.started = collections.Counter()
        self.recorder = self._start('nv_recording', 'nv-recorder', 'recorder',
                                    '-p', f'output:={bag_dir}', '-p', 'discovery_period_s:=0.1',
                                    '-p', 'flush_period_s:=0.2')
        self.backend = self.start_backend(wait=False)
        self.estimator = self.start_estimator(wait=False)
        for process, text in ((self.backend, 'sim_backend started'),
                              (self.estimator, 'estimator started')):
            self.wait_for_log(process, text)
        for topic in RECORDED:
            self.wait_for_log(self.recorder, f'matched {topic} ')
        self.probe.spin_until(lambda: ros_probe.node.count_subscribers('/nv/counts') >= 3
                              and ros_probe.node.count_publishers('/nv/estimate') >= 1,
                              what='the estimator and the recorder matched')
        self.sequencer = self.start_sequencer()

    # ------------------------------------------------------------------ nodes
    def _start(self, package, executable, name, *args):
        self.started[name] += 1
        return self.processes.start(package, executable, *args,
                                    name=f'{name}-{self.started[name]}')

    def wait_for_log(self, process, text, timeout=20.0) -> None:
        """Spin the probe (it keeps receiving) until ``text`` is in the process's output."""
        self.probe.spin_until(lambda: text in process.log() or process.returncode is not None,
                              timeout, f'{text!r} from {process.name}')
        assert process.returncode is None, f'{process.name} exited:\n{process.log()}'

    def start_backend(self, wait=True):
        backend = self._start('nv_sim_backend', 'nv-sim-backend', 'backend',
                              '-p', f'time_scale:={TIME_SCALE}', '-p', 'seed:=5',
                              '-p', f'true_temperature_k:={TRUE_K}')
        if wait:
            self.wait_for_log(backend, 'sim_backend started')
        return backend

    def start_estimator(self, wait=True):
        estimator = self._start('nv_estimator', 'nv-estimator', 'estimator',
                                '-p', f'silence_timeout_s:={SILENCE_S}')
        if wait:
            self.wait_for_log(estimator, 'estimator started')
        return estimator

    def start_sequencer(self):
        return self._start('nv_sequencer', 'nv-sequencer', 'sequencer', '-p', f'shots:={SHOTS}',
                           '-p', f'silence_timeout_s:={SILENCE_S}', '-p', 'period_s:=0.2')

    # ---------------------------------------------------------------- queries
    def statuses(self, node, after=0):
        """Return the ``/diagnostics`` statuses of ``node`` from message ``after`` on."""
        return [a.status[0] for a in self.diagnostics.messages[after:]
                if a.status and a.status[0].name == node]

    def values(self, node, after=0):
        """Key/values of the latest status of ``node``."""
        statuses = self.statuses(node, after)
        return {kv.key: kv.value for kv in statuses[-1].values} if statuses else {}

    def covered(self, after=0):
        """
        Return the estimates after ``after`` that lock onto the truth.

        The main mode holds 99 % of the posterior (a remnant a fringe away may stay: the
        target program does not tell aliases apart) and its narrow interval holds the truth.
        """
        return [e for e in self.estimates.messages[after:] if e.main_mode_probability > 0.99
                and e.credible_low_k <= TRUE_K <= e.credible_high_k
                and e.credible_high_k - e.credible_low_k < 0.05]

    def wait_locked(self, after=0, timeout=40.0, estimates=-1) -> None:
        """
        Spin until an estimate after ``after`` covers the truth and the sequencer tracks.

        The sequencer's status must also count more than ``estimates`` estimates received (a
        sequencer that tracks on from before a fault has not yet seen the new ones).
        """
        mark = len(self.diagnostics)

        def locked():
            return bool(self.covered(after)) and any(
                values['state'] == 'tracking' and int(values['estimates']) > estimates
                for values in ({kv.key: kv.value for kv in s.values}
                               for s in self.statuses(SEQUENCER, mark)))

        self.probe.spin_until(locked, timeout, 'the loop to lock')

    def wait_batches(self, count) -> None:
        """Spin until ``count`` more batches have arrived at the probe."""
        target = len(self.counts) + count
        self.probe.spin_until(lambda: len(self.counts) >= target, what=f'{count} batches')

    # -------------------------------------------------------------- the end
    def stop(self, recorder=True):
        """
        Stop the publishers (SIGINT), let the recorder take everything; read the bag.

        ``self.lost`` is then the recorder's DDS message-lost events per topic.
        """
        running = [p for p in (self.backend, self.estimator, self.sequencer)
                   if p.returncode is None]
        for process in running:
            process.popen.send_signal(signal.SIGINT)
        for process in running:
            assert process.stop(signal.SIGINT) == 0, process.name
        if not recorder:
            return None
        # The publishers have exited: the recorder has everything once two of its
        # diagnostics count the same messages (the bag then says what it got).
        mark = len(self.diagnostics)

        def settled():
            counts = [[kv.value for kv in s.values if kv.key.startswith('count /nv/')]
                      for s in self.statuses(RECORDER, mark)]
            return len(counts) >= 2 and counts[-1] == counts[-2]

        self.probe.spin_until(settled, what="the recorder's counts to settle")
        values = self.values(RECORDER)
        self.lost = {k[len('lost '):]: int(v) for k, v in values.items() if k.startswith('lost ')}
        assert int(values['lost']) == sum(self.lost.values())
        assert self.recorder.stop(signal.SIGINT) == 0
        return read_bag(self.bag_dir)


def read_bag(bag_dir):
    """Decode every message of a finished bag (mcap_ros2): topic -> [msg] in file order."""
    return read_finished_mcap(bag.mcap_paths(bag_dir))


def batch_runs(counts):
    """Return {backend_instance_id: [batch_seq, ...]} in the order of ``counts``."""
    runs = collections.defaultdict(list)
    for msg in counts:
        runs[msg.backend_instance_id].append(msg.batch_seq)
    return dict(runs)


#: Batches of a SIGKILLed backend that may reach one subscriber and not another: the ones in
#: flight when it died (a killed writer cannot resend what a reader has not acknowledged).
IN_FLIGHT_BATCHES = 2


def assert_counts_complete(recorded, seen, killed=None):
    """
    Assert that the bag holds every batch of every backend instance, up to the probe's last.

    The first instance's batches run from 0 (the loop starts once the recorder records). A
    backend started later publishes as soon as it has the latched program, before every
    subscriber may have matched it, so its batches run without a hole from the first the
    recorder received. For the instance ``killed`` (SIGKILLed) the last
    :data:`IN_FLIGHT_BATCHES` may be at the probe and not in the bag, or the other way round.
    Return {instance: [batch_seq, ...]}.
    """
    runs = batch_runs(recorded)
    for index, (instance, seqs) in enumerate(runs.items()):
        start = 0 if index == 0 else seqs[0]
        assert seqs == list(range(start, start + len(seqs))), instance
    last = {}
    for msg in seen:
        last[msg.backend_instance_id] = msg.batch_seq
    assert set(runs) == set(last)
    for instance, seqs in runs.items():
        if instance == killed:
            assert abs(seqs[-1] - last[instance]) <= IN_FLIGHT_BATCHES, (seqs[-1], last)
        else:
            assert seqs[-1] == last[instance], (instance, seqs[-1], last)
    return runs


def estimate_batches(recorded_counts, estimates):
    """
    Map every estimate to (backend instance, batch_seq) of the batch it ends with.

    An estimate is stamped with its batch's lab end; the lab clock of each backend instance
    starts at 0, so the estimates are matched in order, instance after instance. An estimate
    of a batch that is not in the bag (a restarted backend's first batches, published before
    the recorder matched it) maps to None.
    """
    instances, ends = [], {}
    for msg in recorded_counts:
        if msg.backend_instance_id not in ends:
            instances.append(msg.backend_instance_id)
            ends[msg.backend_instance_id] = {}
        ends[msg.backend_instance_id][_lab_ns(msg.lab_time_end_s)] = msg.batch_seq
    mapped, current, last_seq = [], 0, -1
    for estimate in estimates:
        stamp = _stamp_ns(estimate)
        # Within an instance the batches only go forward: an estimate whose stamp is that of
        # an earlier batch of the current instance belongs to a later instance (its lab clock
        # restarted at 0), or to a batch not in the bag.
        later = [i for i in range(current, len(instances)) if stamp in ends[instances[i]]
                 and (i > current or ends[instances[i]][stamp] > last_seq)]
        if not later:
            mapped.append(None)
            continue
        if later[0] != current:
            current, last_seq = later[0], -1
        last_seq = ends[instances[current]][stamp]
        mapped.append((instances[current], last_seq))
    return mapped


def runs_of(batches):
    """Split (instance, batch_seq) pairs into runs of consecutive batches: [(i, first, last)]."""
    runs = []
    for instance, seq in batches:
        if runs and runs[-1][0] == instance and seq == runs[-1][2] + 1:
            runs[-1] = (instance, runs[-1][1], seq)
        else:
            runs.append((instance, seq, seq))
    return runs


def _key(estimate):
    return (_stamp_ns(estimate), estimate.mean_k, estimate.std_k)


def assert_estimates_complete(recorded, seen):
    """
    Assert that every estimate the probe received is in the bag, in the same order.

    For an estimator that both the recorder and the probe matched before its first estimate
    the two are equal; a restarted estimator publishes as soon as it has a batch, before
    either may have matched it, so there only what the probe saw of the first process is
    compared (``seen`` up to the fault).
    """
    keys = iter([_key(e) for e in recorded])
    missing = [key for key in map(_key, seen) if not any(key == k for k in keys)]
    assert not missing, f'{len(missing)} estimates of the probe not in the bag: {missing[:3]}'


def test_a_killed_estimator_restarts_and_the_loop_locks_again(ros_processes, ros_probe,
                                                              tmp_path):
    suite = Suite(ros_processes, ros_probe, tmp_path / 'bag')
    suite.wait_locked()
    suite.wait_batches(5)
    assert suite.estimator.stop(signal.SIGKILL) == -signal.SIGKILL
    before, programs = len(suite.estimates), len(suite.programs)
    suite.wait_batches(5)                        # the loop runs on without estimates
    # The sequencer reports the silence; its count of estimates is then the killed process's.
    mark = len(suite.diagnostics)
    suite.probe.spin_until(lambda: any(
        kv.key == 'estimate_age_s' and kv.value and float(kv.value) > SILENCE_S
        for status in suite.statuses(SEQUENCER, mark) for kv in status.values),
        what='the sequencer to report the silent estimator')
    received = int(suite.values(SEQUENCER, mark)['estimates'])
    log_mark = len(suite.sequencer.log())
    suite.estimator = suite.start_estimator()
    suite.wait_locked(after=before, estimates=received)
    suite.wait_batches(5)
    assert suite.values(ESTIMATOR)['gaps'] == '0'
    kinds = [p.program_id.split('/')[0] for p in suite.programs.messages[programs:]]
    # From its prior (20 K wide, many fringes of the target) the restarted estimator's first
    # estimates are multimodal: a sequencer that receives one loses the lock, goes back to
    # its ladder, localises the fringe again and tracks with the target, retuned. The first
    # estimates are published before DDS may have matched the sequencer with the new process
    # (volatile topic); 10^6-shot batches can narrow the posterior to the right fringe before
    # that, and then the sequencer tracks on with its program. Either way the loop is locked
    # on the truth (wait_locked).
    if 'lost lock' in suite.sequencer.log()[log_mark:]:
        assert 'stage0' in kinds and kinds[-1] == 'retune', kinds
    else:
        assert set(kinds) <= {'retune'}, kinds
    decoded = suite.stop()

    # DDS may report a message of the killed estimator lost (one it was sending when killed);
    # every estimate the probe saw from it is in the bag all the same.
    assert set(suite.lost) <= set(ESTIMATOR_TOPICS) and sum(suite.lost.values()) <= 3, \
        suite.lost
    assert_counts_complete(decoded['/nv/counts'], suite.counts.messages)
    assert_estimates_complete(decoded['/nv/estimate'], suite.estimates.messages[:before])
    # Two estimator processes: the killed one used every batch from batch 0 to (at least)
    # its last estimate the probe saw; the restarted one every batch from the first the
    # recorder has an estimate of, to the last the probe saw.
    runs = runs_of(estimate_batches(decoded['/nv/counts'], decoded['/nv/estimate']))
    seen = estimate_batches(decoded['/nv/counts'], suite.estimates.messages)
    assert len(runs) == 2, runs
    assert runs[0][1] == 0 and runs[0][2] >= seen[before - 1][1]
    assert runs[1][1] > runs[0][2] + 1 and runs[1][2] == seen[-1][1]
    # The recorder took the restarted estimator's publishers as new matches.
    log = suite.recorder.log()
    for topic in ESTIMATOR_TOPICS:
        assert log.count(f'matched {topic} ') == 2, topic


def test_a_killed_sequencer_leaves_the_last_program_running(ros_processes, ros_probe,
                                                            tmp_path):
    suite = Suite(ros_processes, ros_probe, tmp_path / 'bag')
    suite.wait_locked()
    # The probe holds the program that runs: a latched program reaches a subscriber that
    # matched the sequencer late only after the match's handshake, which a kill right after
    # the lock (0.5 s after the sequencer's start) can cut.
    ros_probe.spin_until(lambda: len(suite.programs) > 0 and (
        suite.programs.messages[-1].program_id == suite.counts.messages[-1].program.program_id),
        what='the running program at the probe')
    assert suite.sequencer.stop(signal.SIGKILL) == -signal.SIGKILL
    # A program published just before the kill may still take over at a batch boundary.
    suite.wait_batches(3)
    killed_at, before = len(suite.counts), len(suite.estimates)
    suite.wait_batches(15)
    after = suite.counts.messages[killed_at:]
    assert {m.program.program_id for m in after} == {suite.programs.messages[-1].program_id}
    assert len({m.backend_instance_id for m in suite.counts.messages}) == 1
    # The estimator goes on with every batch, still on the truth.
    ros_probe.spin_until(lambda: len(suite.estimates) >= before + 15, what='15 estimates')
    assert suite.covered(before)
    assert suite.values(ESTIMATOR)['gaps'] == '0'
    decoded = suite.stop()

    assert suite.lost == {}
    assert_counts_complete(decoded['/nv/counts'], suite.counts.messages)
    assert [_key(e) for e in decoded['/nv/estimate']] == list(map(_key, suite.estimates.messages))
    runs = runs_of(estimate_batches(decoded['/nv/counts'], decoded['/nv/estimate']))
    assert len(runs) == 1 and runs[0][1] == 0, runs


def _silent(statuses, text):
    return [s for s in statuses if s.level == DiagnosticStatus.WARN and text in s.message]


def test_a_stopped_backend_is_reported_silent_and_the_loop_recovers(ros_processes,
                                                                    ros_probe, tmp_path):
    suite = Suite(ros_processes, ros_probe, tmp_path / 'bag')
    suite.wait_locked()
    suite.wait_batches(5)
    mark = len(suite.diagnostics)
    assert suite.backend.stop(signal.SIGKILL) == -signal.SIGKILL
    first = suite.counts.messages[-1].backend_instance_id
    # Both nodes that wait for data say so on /diagnostics, and go on.
    ros_probe.spin_until(
        lambda: _silent(suite.statuses(ESTIMATOR, mark), 'backend silent for')
        and _silent(suite.statuses(SEQUENCER, mark), 'estimator silent for'),
        what='the estimator and the sequencer reporting the silence')
    values = suite.values(ESTIMATOR)
    assert values['silent'] == 'True' and float(values['counts_age_s']) > SILENCE_S
    before, mark = len(suite.estimates), len(suite.diagnostics)
    # A new backend: a new instance, the latched program, the same posterior.
    suite.backend = suite.start_backend()
    ros_probe.spin_until(lambda: suite.counts.messages[-1].backend_instance_id != first,
                         what='batches of the new backend')
    ros_probe.spin_until(
        lambda: any(s.level == DiagnosticStatus.OK for s in suite.statuses(ESTIMATOR, mark))
        and any(s.level == DiagnosticStatus.OK for s in suite.statuses(SEQUENCER, mark)),
        what='the estimator and the sequencer back at OK')
    ros_probe.spin_until(lambda: suite.covered(before), what='an estimate on the truth')
    values = suite.values(ESTIMATOR)
    assert (values['restarts'], values['gaps'], values['silent']) == ('1', '0', 'False')
    assert 'batches again' in suite.estimator.log()
    assert 'estimates again' in suite.sequencer.log()
    suite.wait_batches(5)
    decoded = suite.stop()

    assert set(suite.lost) <= {'/nv/counts', '/nv/sim/true_temperature',
                               '/nv/program_status'}, suite.lost
    batches = assert_counts_complete(decoded['/nv/counts'], suite.counts.messages,
                                     killed=first)
    assert list(batches)[0] == first and len(batches) == 2
    assert [_key(e) for e in decoded['/nv/estimate']] == list(map(_key, suite.estimates.messages))
    # One estimator: every batch of the first backend, then every batch of the second from
    # the first it received (the recorder may have matched the new backend a few batches
    # later than the estimator: those estimates have no batch in the bag).
    mapped = estimate_batches(decoded['/nv/counts'], decoded['/nv/estimate'])
    second = list(batches)[1]
    unrecorded = [i for i, m in enumerate(mapped) if m is None]
    assert unrecorded == list(range(len(batches[first]), len(batches[first]) + len(unrecorded)))
    # (... and one or two of them may be the killed backend's last, in flight when it died.)
    assert len(unrecorded) <= batches[second][0] + IN_FLIGHT_BATCHES
    runs = runs_of([m for m in mapped if m is not None])
    # The killed backend's last batch or two were on their way: DDS delivered them to some
    # readers (the bag has them) but cannot repair them for the others once the writer died.
    assert runs[0][:2] == (first, 0) and runs[0][2] >= batches[first][-1] - 2, runs
    assert len(runs) == 2 and runs[1][0] == second, runs
    assert runs[1][1] == batches[second][0] or not unrecorded


def test_a_killed_recorder_leaves_a_file_readable_and_repairable(ros_processes, ros_probe,
                                                                 tmp_path):
    suite = Suite(ros_processes, ros_probe, tmp_path / 'bag')
    suite.wait_locked()
    # Two recorder diagnostics apart: by the second the flush timer (0.2 s) has written every
    # message the first one counted.
    mark = len(suite.diagnostics)
    ros_probe.spin_until(lambda: len(suite.statuses(RECORDER, mark)) >= 2,
                         what="two of the recorder's diagnostics")
    counted = {kv.key: int(kv.value) for kv in suite.statuses(RECORDER, mark)[0].values
               if kv.key.startswith('count ')}
    assert suite.recorder.stop(signal.SIGKILL) == -signal.SIGKILL
    before = len(suite.estimates)
    suite.wait_batches(5)                       # the loop does not depend on the recorder
    ros_probe.spin_until(lambda: len(suite.estimates) > before, what='estimates')
    suite.stop(recorder=False)
    path = tmp_path / 'bag' / 'bag_0.mcap'
    assert not (tmp_path / 'bag' / 'metadata.yaml').exists()

    streamed_file = stream_read_mcap(path)
    streamed, cut = streamed_file.decoded(), streamed_file.error
    assert cut is not None                      # no footer: the file was not finished
    for topic, count in counted.items():
        assert len(streamed[topic[len('count '):]]) >= count, topic
    seqs = [m.batch_seq for m in streamed['/nv/counts']]
    assert seqs == list(range(len(seqs)))
    assert [_key(e) for e in streamed['/nv/estimate']] == [
        _key(e) for e in suite.estimates.messages[:len(streamed['/nv/estimate'])]]

    report = bag.repair(tmp_path / 'bag')
    assert report['files'][0]['repaired']
    assert (tmp_path / 'bag' / 'bag_0.mcap.unfinished').is_file()
    decoded = read_bag(tmp_path / 'bag')
    assert {t: len(m) for t, m in decoded.items()} == {t: len(m) for t, m in streamed.items()}
    assert [m.batch_seq for m in decoded['/nv/counts']] == seqs
    metadata = bag.read_metadata(tmp_path / 'bag')
    assert metadata['message_count'] == sum(len(m) for m in decoded.values())
