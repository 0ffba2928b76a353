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
The simulated backend under bad input and a crash, through the real node process.

A fuzz of malformed programs (and a flood of them) must each be answered on ``program_status``
with a field and a reason, never stop the node or grow its memory, and leave it ready to run
a valid program; a backend killed with SIGKILL and started again picks up the sequencer's
latched program and counts from ``batch_seq`` 0 under a new instance id.
"""

import math
from pathlib import Path
import random
import signal
import time
from typing import Dict, List

from nv_bridge.qos import COUNTS_PUBLISHER_QOS, COUNTS_QOS, PROGRAM_QOS, STATUS_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core.programs import MAX_SHOTS, qsp, ramsey
from nv_msgs_py.msg import PhotonCounts, ProgramStatus
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
from rclpy.qos import QoSProfile

SEED = 20260707
FUZZ_COUNT = 520
FLOOD_COUNT = 1000
#: Fields in which a 0 means unset (rejected), and the durations in which 0 is a value.
UNSET_IF_ZERO = ('tau_s', 't_init_s', 'mw_frequency_hz', 'operating_temperature_k', 't_read_s')
ZERO_ALLOWED = ('t_p_s', 't_dead_s', 't_dose_s')
NON_FINITE_OR_NEGATIVE = (math.nan, math.inf, -math.inf, -1e-9, -1.0, -1e300)
ANGLES = ('alpha_rad', 'beta_rad', 'gamma_rad')
#: ``shots`` and ``depth`` are uint32: 10^12 does not fit. This rclpy does not check the range
#: of an integer field and silently wraps it modulo 2^32 on the wire (10^12 arrives as
#: 3567587328), so the largest value the type holds stands for it: it exceeds MAX_SHOTS = 10^9.
UINT32_MAX = 2 ** 32 - 1
#: The backend's resident memory may grow this much over the fuzz after the baseline (measured:
#: < 1 MB): allocator noise (freed arenas kept, a second 24 MB program decoded where the first
#: was) and the counts of the valid program queued at the end. A leak of the 24 MB program
#: exceeds it; a leak of ~20 kB per program would too (1500 programs after the baseline).
RSS_GROWTH_LIMIT_KB = 30 * 1024
#: Answer to a program of 3 x 10^6 angles: its decoding costs seconds of the node's time.
BIG_TIMEOUT_S = 120.0
#: Wall seconds per batch of the restarted backend (see the restart test).
BATCH_WALL_S = 2.0
#: The backend runs the programs of the test's probe (``/nv_test_probe``, root namespace) and
#: of the sequencer (its default ``program_sources`` trusts only the sequencer).
TRUST_PROBE = ('-p', 'program_sources:=[nv_sequencer, /nv_test_probe]')


def vm_rss_kb(pid: int) -> int:
    """Resident memory of a process, from /proc/<pid>/status, in kB."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise AssertionError(f'no VmRSS in /proc/{pid}/status')


def valid_base(rng: random.Random) -> PulseProgramMsg:
    if rng.random() < 0.5:
        return program_to_msg(ramsey(1e-6, shots=1000))
    return program_to_msg(qsp([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]], 1.5e-6,
                              shots=1000))


def bad_duration(msg: PulseProgramMsg, rng: random.Random) -> None:
    name = rng.choice(UNSET_IF_ZERO + ZERO_ALLOWED)
    values = NON_FINITE_OR_NEGATIVE + ((0.0,) if name in UNSET_IF_ZERO else ())
    setattr(msg, name, rng.choice(values))


def bad_angles(msg: PulseProgramMsg, rng: random.Random) -> None:
    n = len(msg.alpha_rad)        # depth + 1 of the valid base (bad_depth comes later)
    kind = rng.randrange(3)
    if kind == 0:                 # all three of the same wrong length
        lengths = [rng.choice([0, n - 1, n + 1, n + 7])] * 3
    elif kind == 1:               # unequal lengths
        lengths = [n, n, n]
        lengths[rng.randrange(3)] = rng.choice([0, n - 1, n + 1])
    else:                         # right lengths, a non-finite angle
        lengths = [n, n, n]
    for name, length in zip(ANGLES, lengths):
        setattr(msg, name, [rng.uniform(-math.pi, math.pi) for _ in range(length)])
    if kind == 2:
        name = rng.choice(ANGLES)
        values = list(getattr(msg, name))
        values[rng.randrange(n)] = rng.choice((math.nan, math.inf, -math.inf))
        setattr(msg, name, values)


def bad_shots(msg: PulseProgramMsg, rng: random.Random) -> None:
    msg.shots = rng.choice([0, MAX_SHOTS + 1, UINT32_MAX])


def bad_protocol(msg: PulseProgramMsg, rng: random.Random) -> None:
    msg.protocol = rng.choice(['', 'bogus', 'RAMSEY', ' ramsey', 'ramsey\t', 'q' * 1000,
                               'spin_echo' if msg.depth != 2 else '',
                               'cpmg' if msg.depth % 2 else ''])


def bad_depth(msg: PulseProgramMsg, rng: random.Random) -> None:
    # The angle arrays keep their length: they no longer match (depth 10^6 with matching
    # arrays is sent separately, see big_programs).
    msg.depth = rng.choice([0, 101, 10 ** 6, UINT32_MAX])


#: In this order (bad_depth last, so that bad_angles sees the base's depth).
MUTATIONS = (bad_duration, bad_angles, bad_shots, bad_protocol, bad_depth)


def fuzz_programs(rng: random.Random, count: int, prefix: str) -> List[PulseProgramMsg]:
    """``count`` malformed programs: 1 to 3 mutations of a valid one, unique program_id."""
    programs = []
    for index in range(count):
        msg = valid_base(rng)
        chosen = set(rng.sample(MUTATIONS, rng.randint(1, 3)))
        for mutate in MUTATIONS:
            if mutate in chosen:
                mutate(msg, rng)
        if rng.random() < 0.3:
            msg.content_hash = ''           # an empty string where a hash is expected
        elif rng.random() < 0.1:
            msg.content_hash = 'f' * 64     # a hash that is not this program's
        msg.program_id = f'{prefix}/{index}'
        programs.append(msg)
    return programs


def big_programs() -> List[PulseProgramMsg]:
    """Depth 10^6 with matching angle arrays (3 x 10^6 angles, 24 MB on the wire), twice."""
    programs = []
    for index in range(2):
        msg = program_to_msg(ramsey(1e-6, shots=1000), program_id=f'big/{index}')
        msg.depth = 10 ** 6
        for name in ANGLES:
            setattr(msg, name, [0.25 * index] * (10 ** 6 + 1))
        programs.append(msg)
    return programs


class Answers:
    """Program statuses received, by program_id (the last one of each id)."""

    def __init__(self) -> None:
        self.by_id: Dict[str, ProgramStatus] = {}
        self.count = 0

    def __call__(self, msg: ProgramStatus) -> None:
        self.by_id[msg.program_id] = msg
        self.count += 1


def round_trip(probe, publisher, answers: Answers, msg: PulseProgramMsg,
               timeout: float = 20.0, resend_s: float = 2.0) -> ProgramStatus:
    """
    Publish ``msg`` and spin until its answer arrives (sent again every ``resend_s``).

    The first program after discovery can be lost (see Probe.publish_until_received), hence
    the resend; an answer given twice only replaces itself in ``answers``.
    """
    deadline = time.monotonic() + timeout
    while msg.program_id not in answers.by_id:
        if time.monotonic() > deadline:
            raise AssertionError(f'no answer to {msg.program_id} after {timeout} s')
        publisher.publish(msg)
        end = min(deadline, time.monotonic() + resend_s)
        while msg.program_id not in answers.by_id and time.monotonic() < end:
            probe.executor.spin_once(timeout_sec=0.05)
    return answers.by_id[msg.program_id]


def assert_rejected(status: ProgramStatus, msg: PulseProgramMsg) -> None:
    assert not status.accepted, f'{msg.program_id} accepted: {msg}'
    assert status.field, f'{msg.program_id}: rejected without a field ({status.reason!r})'
    assert status.reason, f'{msg.program_id}: rejected without a reason'
    assert status.content_hash == msg.content_hash


def test_fuzzed_programs_are_answered_and_the_backend_survives(ros_processes, ros_probe):
    rng = random.Random(SEED)
    answers = Answers()
    # Deeper than the backend's status queue (50): the flood's answers are not lost here.
    ros_probe.node.create_subscription(ProgramStatus, '/nv/program_status', answers,
                                       QoSProfile(depth=2 * FLOOD_COUNT,
                                                  reliability=STATUS_QOS.reliability,
                                                  durability=STATUS_QOS.durability))
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', qos=COUNTS_QOS)
    publisher = ros_probe.publisher(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    backend = ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p', 'time_scale:=0.0',
                                  *TRUST_PROBE)
    ros_probe.wait_for_subscribers(publisher)

    fuzz = fuzz_programs(rng, FUZZ_COUNT, 'fuzz')
    big = big_programs()
    # `program` is keep-last-1 (latched): a program published before the backend has taken
    # the previous one replaces it in both queues, so the fuzz goes one round trip at a time
    # and every program of it must be answered.
    # Warm up, then the memory baseline: the first answers load code and size buffers, and
    # the first program of 3 x 10^6 angles raises the high-water mark of the allocator once
    # (the node decodes it into Python floats before it checks the depth); what must stay
    # flat is the memory over everything after it, which includes a second such program.
    big_s = []
    for msg in fuzz[:20] + big[:1] + fuzz[20:] + big[1:]:
        start = time.monotonic()
        timeout = BIG_TIMEOUT_S if msg.program_id.startswith('big/') else 20.0
        assert_rejected(round_trip(ros_probe, publisher, answers, msg, timeout=timeout,
                                   resend_s=timeout), msg)
        if msg.program_id.startswith('big/'):
            big_s.append(time.monotonic() - start)
        if msg is fuzz[39]:
            rss_before_kb = vm_rss_kb(backend.popen.pid)
        assert backend.returncode is None, backend.log()

    # The flood: 1000 programs within about a second, without waiting for answers, from a
    # sender that keeps them all (a keep-last-1 sender like the sequencer's latch would
    # replace unacknowledged ones). The backend queues 1000 (PROGRAM_SUBSCRIPTION_QOS) and
    # judges ~3000 a second, so every one must be answered, none accepted.
    flood_publisher = ros_probe.publisher(
        PulseProgramMsg, '/nv/program',
        qos=QoSProfile(depth=FLOOD_COUNT, reliability=PROGRAM_QOS.reliability,
                       durability=PROGRAM_QOS.durability))
    ros_probe.wait_for_subscribers(flood_publisher)
    flood = fuzz_programs(rng, FLOOD_COUNT, 'flood')
    start = time.monotonic()
    for index, msg in enumerate(flood):
        flood_publisher.publish(msg)
        ahead = start + (index + 1) / FLOOD_COUNT - time.monotonic()
        if ahead > 0:
            ros_probe.executor.spin_once(timeout_sec=ahead)
    flood_s = time.monotonic() - start
    assert flood_s < 3.0        # paced at 1 ms a program; slower only on a loaded machine
    ros_probe.spin_until(lambda: all(m.program_id in answers.by_id for m in flood), 60.0,
                         'an answer to every program of the flood')
    answered = [msg for msg in flood if msg.program_id in answers.by_id]
    for msg in answered:
        assert_rejected(answers.by_id[msg.program_id], msg)
    assert backend.returncode is None, backend.log()

    # A valid program after all that is accepted and run.
    valid = program_to_msg(ramsey(1e-6, shots=1000), program_id='valid/after-fuzz')
    assert valid.content_hash
    status = round_trip(ros_probe, publisher, answers, valid)
    assert status.accepted, status.reason
    ros_probe.spin_until(
        lambda: any(c.program.content_hash == valid.content_hash for c in counts.messages),
        what='counts of the valid program')
    rss_after_kb = vm_rss_kb(backend.popen.pid)
    assert backend.returncode is None, backend.log()
    assert rss_after_kb - rss_before_kb < RSS_GROWTH_LIMIT_KB, (rss_before_kb, rss_after_kb)
    print(f'fuzz: {len(fuzz) + len(big)} answered (depth 10^6 in {big_s} s); flood: '
          f'{len(answered)} of {FLOOD_COUNT} answered, sent in {flood_s:.2f} s; '
          f'VmRSS {rss_before_kb} -> {rss_after_kb} kB')
    # Logged once per kind of error, not once per program.
    assert backend.log().count('rejected program') < 20, backend.log()[-3000:]


def test_a_restarted_backend_picks_up_the_latched_program(ros_processes, ros_probe):
    programs = ros_probe.subscribe(PulseProgramMsg, '/nv/program', qos=PROGRAM_QOS)
    # Transient-local, as the backends publish counts: a batch published before the probe
    # matched backend B is still delivered (it was not, once, in a fresh-clone run).
    counts = ros_probe.subscribe(PhotonCounts, '/nv/counts', qos=COUNTS_PUBLISHER_QOS)
    sequencer = ros_processes.start('nv_sequencer', 'nv-sequencer', '-p', 'protocol:=ramsey',
                                    '-p', 'closed_loop:=false')
    sequencer.wait_for_log('published target/0')
    latched = ros_probe.wait_for_messages(programs, what='the latched program')[0]
    first = ros_processes.start('nv_sim_backend', 'nv-sim-backend', '-p', 'time_scale:=0.0',
                                name='backend-A')
    ros_probe.wait_for_messages(counts, 3, what='counts of backend A')
    batch_a = counts.messages[0]
    instance_a = batch_a.backend_instance_id
    assert instance_a
    assert batch_a.program.content_hash == latched.content_hash
    assert first.stop(signal.SIGKILL) == -signal.SIGKILL

    # Backend B runs at a time_scale at which one batch takes BATCH_WALL_S of wall time, so
    # that the probe has matched B's counts publisher before B's batch 0 is due (a volatile
    # subscriber gets nothing published before it matched; discovery of B by the probe and
    # of the sequencer by B happen at about the same time).
    batch_lab_s = batch_a.lab_time_end_s - batch_a.lab_time_start_s
    assert batch_lab_s > 0.0
    second = ros_processes.start('nv_sim_backend', 'nv-sim-backend',
                                 '-p', f'time_scale:={batch_lab_s / BATCH_WALL_S:.6g}',
                                 name='backend-B')
    ros_probe.spin_until(
        lambda: sum(c.backend_instance_id != instance_a for c in counts.messages) >= 2,
        timeout=60.0, what='2 batches of backend B')
    from_b = [c for c in counts.messages if c.backend_instance_id != instance_a]
    assert from_b[0].backend_instance_id == from_b[1].backend_instance_id
    assert [c.batch_seq for c in from_b[:2]] == [0, 1], [
        (c.batch_seq, c.lab_time_start_s) for c in from_b]
    assert from_b[0].lab_time_start_s == 0.0
    assert from_b[1].lab_time_start_s == from_b[0].lab_time_end_s
    assert all(c.program.content_hash == latched.content_hash for c in from_b)
    # Without a new publication from the sequencer: it published once, at start-up.
    assert len(programs.messages) == 1
    assert sequencer.log().count('published ') == 1
    assert sequencer.returncode is None and second.returncode is None
