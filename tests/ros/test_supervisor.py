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
The pip-only supervisor, ``nv-suite``: the installed console script with real node processes.

It starts the four nodes of the suite (the estimates flow, the bag is written and readable),
relays their output prefixed ``[ns/role]``, stops cleanly on SIGINT and SIGTERM (exit code 0),
reports a node that dies and restarts it with ``--respawn`` (exit code 1 all the same), and
without ``--respawn`` stops the suite when a node dies. The ``Supervisor`` class's own rules
(grace period, partial lines, command lines) are checked with small Python processes.
"""

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from mcap_read import stream_read_mcap, topic_counts
from nv_bridge import node_runtime
from nv_bridge.qos import RESULTS_QOS
from nv_bringup import suite
from nv_bringup.supervisor import parse_param, suite_commands, Supervisor
from nv_msgs_py.msg import TemperatureEstimate
import pytest
from suite_run import nv_suite_path, SuiteRun, TIMEOUT_S
import yaml

#: Fast settings: lab time at 50x wall time.
FAST = ('--param', 'sim_backend:time_scale=50.0')
#: A process per node (the supervision of each node's process); the default is composed.
SEPARATE = ('--no-compose',)
ROLES = ('recorder', 'sequencer', 'sim_backend', 'estimator')
#: The container of the default (composed) stack.
CONTAINER = 'nv/sequencer+sim_backend+estimator'


def metadata_counts(bag: Path) -> dict:
    """Messages per topic (those with any) that the bag's ``metadata.yaml`` lists."""
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count'] if t['message_count']}


def streamed_topics(bag_dir: Path) -> set:
    """Return the topics with at least one message in the chunks written so far."""
    topics = set()
    for path in sorted(Path(bag_dir).glob('*.mcap*')):
        streamed = stream_read_mcap(path)
        topics |= {streamed.channels[m.channel_id].topic for m in streamed.messages}
    return topics


def kill_and_wait(run: SuiteRun, name: str) -> None:
    """SIGKILL a node of the suite; wait until the supervisor reports it and restarts it."""
    pid = run.pid(name)
    subprocess.run(['kill', '-KILL', str(pid)], check=True)
    run.wait_for_log(rf'^\[supervisor\] {re.escape(name)} died \(killed by SIGKILL, pid {pid}\)$')
    assert run.pid(name, restart=1) != pid


class TestSuiteRuns:
    """The four nodes run, their output is relayed, and the stop is clean."""

    def test_nodes_run_are_recorded_and_stop_cleanly_on_sigint(self, run_suite, ros_probe,
                                                               tmp_path):
        estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
        run = run_suite('--record', str(tmp_path / 'rec'), *FAST, *SEPARATE)
        ros_probe.wait_for_messages(estimates, 3, timeout=TIMEOUT_S, what='estimates')
        for role in ROLES:
            run.wait_for_log(rf'^\[nv/{role}\] \[INFO\] \[\d+\.\d+\] \[nv\.nv_{role}\]: ')
        ros_probe.wait_for_publishers('/nv/program')
        assert ros_probe.node.count_publishers('/nv/program') == 1
        # The recorder discovers topics every 0.5 s: stop only after its written chunks hold
        # the sequencer's, the estimator's and the backend's topics.
        topics = {'/nv/program', '/nv/estimate', '/nv/counts'}
        ros_probe.spin_until(lambda: topics <= streamed_topics(tmp_path / 'rec' / 'nv'),
                             what=f'{sorted(topics)} in the bag')
        assert run.popen.poll() is None
        assert run.stop(signal.SIGINT) == 0, run.log()
        out = run.log()
        for role in ROLES:
            assert f'[supervisor] nv/{role} exited with code 0' in out
        assert '[supervisor] every node stopped cleanly' in out
        bag = tmp_path / 'rec' / 'nv'
        counts = topic_counts(bag)
        assert counts == metadata_counts(bag)
        assert counts['/nv/estimate'] >= 1 and counts['/nv/counts'] >= 1
        assert counts['/nv/program'] >= 1

    def test_sigterm_stops_cleanly(self, run_suite, ros_probe):
        estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
        run = run_suite('--no-record', *FAST, *SEPARATE)
        ros_probe.wait_for_messages(estimates, 1, timeout=TIMEOUT_S, what='estimates')
        assert run.stop(signal.SIGTERM) == 0, run.log()
        out = run.log()
        for role in ('sequencer', 'sim_backend', 'estimator'):
            assert f'[supervisor] nv/{role} exited with code 0' in out
        assert 'nv/recorder' not in out


class TestComposedStack:
    """By default the sequencer, backend and estimator are one container process."""

    def test_the_container_runs_the_three_nodes_and_stops_cleanly(self, run_suite, ros_probe,
                                                                  tmp_path):
        estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
        run = run_suite('--record', str(tmp_path / 'rec'), *FAST)
        ros_probe.wait_for_messages(estimates, 3, timeout=TIMEOUT_S, what='estimates')
        container = run.pid(CONTAINER)
        assert run.pid('nv/recorder') != container
        # Each node's log comes under the container's name, with the node's own logger.
        for role in ('sequencer', 'sim_backend', 'estimator'):
            run.wait_for_log(rf'^\[{re.escape(CONTAINER)}\] \[INFO\] \[\d+\.\d+\] '
                             rf'\[nv\.nv_{role}\]: ')
        # Three nodes in the graph, one DDS participant (one process, one context).
        ros_probe.spin_until(lambda: {'nv_sequencer', 'nv_sim_backend', 'nv_estimator'} <= {
            name for name, ns in ros_probe.node.get_node_names_and_namespaces()
            if ns == '/nv'}, what='the three nodes in the graph')
        topics = {'/nv/program', '/nv/estimate', '/nv/counts'}
        ros_probe.spin_until(lambda: topics <= streamed_topics(tmp_path / 'rec' / 'nv'),
                             what=f'{sorted(topics)} in the bag')
        assert run.stop(signal.SIGINT) == 0, run.log()
        out = run.log()
        assert f'[supervisor] {CONTAINER} exited with code 0' in out
        assert '[supervisor] nv/recorder exited with code 0' in out
        # Every node of the container flushed before it said it releases (then the recorder).
        for role in ('sequencer', 'sim_backend', 'estimator'):
            assert re.search(rf'^\[{re.escape(CONTAINER)}\] .*\[nv\.nv_{role}\]: releasing '
                             r'ROS resources', out, re.MULTILINE), role
        bag = tmp_path / 'rec' / 'nv'
        assert topic_counts(bag) == metadata_counts(bag)

    def test_a_killed_container_is_reported_and_respawned(self, run_suite, ros_probe):
        estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
        run = run_suite('--respawn', '--respawn-delay', '0.2', '--no-record', *FAST)
        ros_probe.wait_for_messages(estimates, 1, timeout=TIMEOUT_S, what='estimates')
        kill_and_wait(run, CONTAINER)
        seen = len(estimates)
        ros_probe.wait_for_messages(estimates, seen + 3, timeout=TIMEOUT_S,
                                    what="the new container's estimates")
        assert run.stop() == 1, run.log()                    # a death is a fault
        assert f'[supervisor] FAILED: {CONTAINER} died (killed by SIGKILL)' in run.log()

    def test_the_container_command_holds_each_nodes_own_arguments(self, tmp_path):
        commands = suite_commands(['nv'], tmp_path)
        composed = suite_commands(['nv'], tmp_path, compose=True)
        assert list(composed) == ['nv/recorder', CONTAINER]
        assert composed['nv/recorder'] == commands['nv/recorder']
        argv = composed[CONTAINER]
        assert Path(argv[0]).name == 'nv-container'
        # Each node gets exactly the arguments of its own process, after --node <executable>.
        expected = argv[:1]
        for role in ('sequencer', 'sim_backend', 'estimator'):
            own = commands[f'nv/{role}']
            expected += ['--node', Path(own[0]).name] + own[1:]
        assert argv == expected
        # The pulse streamer driver stays a process of its own (it owns a device).
        hardware = suite_commands(['nv'], tmp_path, backend='pulse_streamer', compose=True)
        assert list(hardware) == ['nv/recorder', 'nv/sequencer+estimator', 'nv/pulse_streamer']
        assert suite.bring_up_argv('nv/sequencer+estimator') is None
        assert suite.stop_stage(CONTAINER) == 0 and suite.stop_stage('nv/recorder') == 1

    def test_compose_all_puts_the_recorder_in_the_container_first(self, tmp_path):
        commands = suite_commands(['nv'], tmp_path)
        composed = suite_commands(['nv'], tmp_path, compose='all')
        name = 'nv/recorder+sequencer+sim_backend+estimator'
        assert list(composed) == [name]
        expected = composed[name][:1]
        for role in ('recorder', 'sequencer', 'sim_backend', 'estimator'):
            own = commands[f'nv/{role}']
            expected += ['--node', Path(own[0]).name] + own[1:]
        assert composed[name] == expected
        # A restarted container's recorder writes a new bag (-p output:=<dir>.1).
        assert f'output:={tmp_path / "nv"}.1' in suite.respawn_argv(composed[name], 1)
        hardware = suite_commands(['nv'], tmp_path, backend='pulse_streamer', compose='all')
        assert list(hardware) == ['nv/recorder+sequencer+estimator', 'nv/pulse_streamer']
        # The analysis host of several: its estimator and recorder in one process.
        placed = suite_commands(['nv'], tmp_path, compose='all', roles=['estimator', 'recorder'])
        assert list(placed) == ['nv/recorder+estimator']
        assert suite_commands(['nv'], tmp_path, compose='none') == commands

    @pytest.mark.parametrize('value, mode', [
        (True, 'loop'), (False, 'none'), ('true', 'loop'), ('FALSE', 'none'), ('0', 'none'),
        ('on', 'loop'), ('all', 'all'), (' Loop ', 'loop'), ('none', 'none')])
    def test_compose_modes_and_flags(self, value, mode):
        assert suite.compose_mode(value) == mode

    def test_an_unknown_compose_mode_is_refused(self, tmp_path):
        with pytest.raises(suite.SuiteError, match='compose: expected one of none, loop, all'):
            suite.compose_mode('everything')
        for args in (['--compose', 'everything'], ['--compose', 'all', '--no-compose']):
            done = subprocess.run([str(nv_suite_path()), *args], capture_output=True,
                                  text=True, timeout=60)
            assert done.returncode == 2, (args, done.stderr)
            last = done.stderr.strip().splitlines()[-1]
            assert 'error' in last and 'compose' in last, done.stderr


class TestNodeDeaths:
    """A node that dies is reported; --respawn restarts it, otherwise the suite stops."""

    def test_killed_nodes_are_reported_and_respawned(self, run_suite, ros_probe, tmp_path):
        estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
        record = tmp_path / 'rec'
        run = run_suite('--respawn', '--respawn-delay', '0.2', '--record', str(record), *FAST,
                        *SEPARATE)
        ros_probe.wait_for_messages(estimates, 1, timeout=TIMEOUT_S, what='estimates')
        kill_and_wait(run, 'nv/estimator')
        seen = len(estimates)                # the old estimator is dead: new ones are new
        kill_and_wait(run, 'nv/recorder')
        run.wait_for_log(r'^\[nv/estimator\] .*: estimator started: ', count=2)
        ros_probe.wait_for_messages(estimates, seen + 3, timeout=TIMEOUT_S,
                                    what="the new estimator's estimates")
        # The new recorder writes a new bag next to the old one.
        restarted = '[supervisor] restarted nv/recorder'
        run.wait_for_log(r'^\[nv/recorder\] .*recording /nv/\* and /diagnostics to '
                         + re.escape(str(record / 'nv.1')), after=restarted)
        # It matches the new estimator (a killed one's publisher may linger in the graph):
        # wait until its written chunks hold an estimate.
        ros_probe.spin_until(lambda: '/nv/estimate' in streamed_topics(record / 'nv.1'),
                             what='an estimate in the new bag')
        assert run.popen.poll() is None
        assert run.stop() == 1, run.log()                    # a death is a fault
        out = run.log()
        for role in ROLES:
            assert f'[supervisor] nv/{role} exited with code 0' in out
        assert ('[supervisor] FAILED: nv/estimator died (killed by SIGKILL); nv/recorder died '
                '(killed by SIGKILL)') in out
        assert topic_counts(record / 'nv.1')['/nv/estimate'] >= 1
        assert topic_counts(record / 'nv.1') == metadata_counts(record / 'nv.1')

    def test_without_respawn_a_death_stops_the_suite(self, run_suite, ros_probe):
        estimates = ros_probe.subscribe(TemperatureEstimate, '/nv/estimate', RESULTS_QOS)
        run = run_suite('--no-record', *FAST, *SEPARATE)
        ros_probe.wait_for_messages(estimates, 1, timeout=TIMEOUT_S, what='estimates')
        pid = run.pid('nv/sim_backend')
        subprocess.run(['kill', '-KILL', str(pid)], check=True)
        assert run.wait() == 1, run.log()                    # by itself, not asked to
        out = run.log()
        assert f'[supervisor] nv/sim_backend died (killed by SIGKILL, pid {pid})' in out
        assert 'respawning' not in out
        for role in ('sequencer', 'estimator'):
            assert f'[supervisor] nv/{role} exited with code 0' in out
        assert 'recorder' not in out

    def test_nodes_do_not_outlive_a_killed_supervisor(self, run_suite):
        run = run_suite('--no-record', *FAST, *SEPARATE)
        pids = [run.pid(f'nv/{role}') for role in ('sequencer', 'sim_backend', 'estimator')]
        run.wait_for_log(r'^\[nv/estimator\] .*: estimator started: ')
        run.popen.kill()
        run.wait()

        def alive(pid):
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return False
            return True

        deadline = time.monotonic() + TIMEOUT_S
        while any(alive(pid) for pid in pids):
            assert time.monotonic() < deadline, [pid for pid in pids if alive(pid)]
            time.sleep(0.05)


class TestCommandLine:

    def test_bad_options_exit_with_code_2(self):
        for args in (['--param', 'bogus:x=1'], ['--namespace', '1nv'],
                     ['--params-file', '/nonexistent.yaml'], ['--sensors', '0'],
                     ['--discovery-range', 'everywhere']):
            done = subprocess.run([str(nv_suite_path()), *args], capture_output=True,
                                  text=True, timeout=60)
            assert done.returncode == 2, (args, done.stdout, done.stderr)
            assert 'error' in done.stderr

    def test_help_documents_sensors_and_recording(self):
        done = subprocess.run([str(nv_suite_path()), '--help'], capture_output=True,
                              text=True, timeout=60)
        assert done.returncode == 0
        assert 'usage: nv-suite' in done.stdout
        assert 'ONE RECORDER PER SENSOR' in done.stdout and '--respawn' in done.stdout
        assert '--discovery-range' in done.stdout
        assert 'ROS_AUTOMATIC_DISCOVERY_RANGE' in done.stdout

    def test_commands_of_two_sensors(self, tmp_path):
        extra = tmp_path / 'extra.yaml'
        commands = suite_commands(['nv0', '/lab/nv1'], tmp_path, [extra],
                                  {'sim_backend': {'seed': 3, 'time_scale': 2.0},
                                   'lab/nv1/sim_backend': {'seed': 4},
                                   'nv0/sequencer': {'closed_loop': False}})
        assert list(commands) == [f'{ns}/{role}' for ns in ('nv0', 'lab/nv1') for role in ROLES]
        share = str(suite.params_file_path(suite.SUITE_PARAMS))
        assert commands['lab/nv1/sim_backend'] == [
            str(suite.executable_path(suite.SIM_BACKEND)), '--ros-args',
            '-r', '__node:=nv_sim_backend', '-r', '__ns:=/lab/nv1', '--params-file', share,
            '--params-file', str(extra), '-p', 'start_gate_node:=nv_recorder', '-p', 'seed:=4',
            '-p', 'time_scale:=2.0']
        assert commands['nv0/sim_backend'][-4:] == ['-p', 'seed:=3', '-p', 'time_scale:=2.0']
        assert commands['nv0/sequencer'][-2:] == ['-p', 'closed_loop:=false']
        assert commands['lab/nv1/recorder'][-2:] == ['-p', f'output:={tmp_path}/lab_nv1']
        # Without a recorder, no start gate: the backend must not wait for one.
        assert 'recorder' not in ' '.join(suite_commands(['nv'], None))
        # The start gate can be turned off (or pointed elsewhere) like any parameter.
        assert suite_commands(['nv'], tmp_path, (), {'sim_backend': {'start_gate_node': ''}})[
            'nv/sim_backend'][-2:] == ['-p', "start_gate_node:=''"]

    def test_commands_on_the_pulse_streamer_backend(self):
        commands = suite_commands(['nv'], None, (), {'pulse_streamer': {'transport': 'simulated'}},
                                  backend='pulse_streamer')
        assert list(commands) == ['nv/sequencer', 'nv/pulse_streamer', 'nv/estimator']
        rig = str(suite.params_file_path('nv_pulse_streamer/config/pulse_streamer.yaml'))
        share = str(suite.params_file_path(suite.SUITE_PARAMS))
        assert commands['nv/pulse_streamer'] == [
            str(suite.executable_path(suite.PULSE_STREAMER)), '--ros-args',
            '-r', '__node:=nv_pulse_streamer', '-r', '__ns:=/nv', '--params-file', rig,
            '--params-file', share, '-p', 'transport:=simulated']
        with pytest.raises(suite.SuiteError, match='not started'):
            suite_commands(['nv'], None, (), {'sim_backend': {'seed': 1}},
                           backend='pulse_streamer')
        with pytest.raises(suite.SuiteError, match='unknown backend'):
            suite_commands(['nv'], None, backend='opx')

    @pytest.mark.parametrize('overrides', [
        pytest.param({'bogus': {'x': 1}}, id='unknown-role'),
        pytest.param({'nv9/estimator': {'x': 1}}, id='namespace-not-started'),
    ])
    def test_overrides_of_nodes_not_started_are_refused(self, overrides):
        with pytest.raises(suite.SuiteError, match='not started'):
            suite_commands(['nv'], None, (), overrides)

    def test_parse_param(self):
        assert parse_param('nv2/sim_backend:true_temperature_k=306.5') == (
            'nv2/sim_backend', 'true_temperature_k', '306.5')
        assert parse_param('estimator:prior_low_k=290') == ('estimator', 'prior_low_k', '290')
        with pytest.raises(suite.SuiteError, match='ROLE:NAME=VALUE'):
            parse_param('estimator.prior_low_k=290')

    def test_a_restarted_recorder_gets_a_new_output(self):
        argv = ['rec', '--ros-args', '-p', 'output:=/r/nv', '-p', 'seed:=1']
        assert suite.respawn_argv(argv, 2) == ['rec', '--ros-args', '-p', 'output:=/r/nv.2',
                                               '-p', 'seed:=1']
        assert suite.respawn_argv(['est', '--ros-args', '-p', 'seed:=1'], 1) == [
            'est', '--ros-args', '-p', 'seed:=1']


def _python(code: str) -> list:
    return [sys.executable, '-c', code]


def _poll_until(supervisor, condition, lines, timeout=30.0):
    """Poll the supervisor until ``condition()``; fail with its output after ``timeout``."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, lines
        supervisor.poll(0.1)


class TestSupervisorClass:
    """The class on small Python processes (no ROS): output, grace period, deaths."""

    def test_output_is_relayed_by_line_with_prefixes(self):
        lines = []
        commands = {'a': _python('import sys; print("one"); sys.stdout.write("tw"); '
                                 'sys.stdout.flush(); sys.stderr.write("o\\nthree")'),
                    'b': _python('print("b says")')}
        supervisor = Supervisor(commands, echo=lambda p, line: lines.append((p, line)))
        supervisor.start()
        deadline = time.monotonic() + 30
        while len(supervisor.deaths) < 2 and time.monotonic() < deadline:
            supervisor.poll(0.1)
        assert [d.returncode for d in supervisor.deaths] == [0, 0]   # exits not asked for
        assert supervisor.stop() == 1
        relayed = [(p, line) for p, line in lines if p != 'supervisor']
        assert [line for p, line in relayed if p == 'a'] == ['one', 'two', 'three']
        assert [line for p, line in relayed if p == 'b'] == ['b says']

    @pytest.mark.parametrize('environment, expected', [
        pytest.param({}, 'LOCALHOST', id='default-localhost'),
        pytest.param({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, 'SUBNET',
                     id='the-environment-says-otherwise'),
    ])
    def test_nodes_discover_on_this_host_unless_told_otherwise(self, environment, expected):
        lines = []
        env = {k: v for k, v in os.environ.items() if k != 'ROS_AUTOMATIC_DISCOVERY_RANGE'}
        env.update(environment)
        commands = {'a': _python('import os; print(os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"])')}
        supervisor = Supervisor(commands, env=env, echo=lambda p, line: lines.append((p, line)))
        supervisor.start()
        deadline = time.monotonic() + 30
        while not supervisor.deaths and time.monotonic() < deadline:
            supervisor.poll(0.1)
        supervisor.stop()
        assert [line for p, line in lines if p == 'a'] == [expected]

    @pytest.mark.parametrize('code, expected', [
        pytest.param(0, 'node is active (configured and activated)', id='active'),
        pytest.param(1, 'node could not be brought up (exit code 1)', id='refused'),
    ])
    def test_a_managed_node_is_brought_up_after_its_start(self, code, expected):
        # bring_up: the command after each start of a managed node (nv_bridge.lifecycle up);
        # here one that waits for the node's word, then exits with ``code``.
        lines = []
        node = _python('import time\ntry:\n print("serving", flush=True); time.sleep(60)\n'
                       'except KeyboardInterrupt:\n pass')
        helper = _python(f'import sys, time; time.sleep(0.3); print("state"); sys.exit({code})')
        supervisor = Supervisor({'node': node, 'plain': node}, respawn=False,
                                bring_up=lambda name: helper if name == 'node' else None,
                                echo=lambda p, line: lines.append(f'[{p}] {line}'))

        def said():
            return any(line.startswith(f'[supervisor] {expected}') for line in lines)

        exit_code = supervisor.run(duration_s=20.0, until=said)
        assert said(), lines
        assert '[node (lifecycle)] state' in lines                 # its output relayed
        assert sum(line.startswith('[supervisor] bringing up') for line in lines) == 1
        assert exit_code == (0 if code == 0 else 1)
        if code:
            assert '[supervisor] stopping the suite: a node died or could not be brought up ' \
                '(use --respawn to restart a node that dies)' in lines

    def test_a_node_that_ignores_sigint_is_killed_after_the_grace_period(self):
        lines = []
        # As a node of the suite (nv_bridge.node_runtime): SIGUSR1 dumps its threads' stacks.
        stubborn = _python('import faulthandler, signal, time\n'
                           'faulthandler.register(signal.SIGUSR1, all_threads=True)\n'
                           'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
                           'def hang_here():\n time.sleep(60)\n'
                           'print("ready", flush=True); hang_here()')
        polite = _python('import time\ntry:\n print("ready", flush=True); time.sleep(60)\n'
                         'except KeyboardInterrupt:\n pass')
        supervisor = Supervisor({'stubborn': stubborn, 'polite': polite}, grace_s=0.5,
                                echo=lambda p, line: lines.append(f'[{p}] {line}'))
        with supervisor:
            _poll_until(supervisor, lambda: lines.count('[stubborn] ready')
                        + lines.count('[polite] ready') == 2, lines)
            started = time.monotonic()
            assert supervisor.stop() == 1
        assert time.monotonic() - started < 10
        assert '[supervisor] stubborn did not exit within 0.5 s of SIGINT: SIGKILL' in lines
        # Where it hung, as the supervisor's lines (shown by nv-demo --quiet too).
        dump = lines.index('[supervisor] stubborn: its threads when it was killed:')
        stack = [line for line in lines[dump:] if line.startswith('[supervisor]   ')]
        assert any('in hang_here' in line for line in stack), lines
        assert '[supervisor] stubborn exited: killed by SIGKILL' in lines
        tail = [line for line in lines if line.startswith('[supervisor] stubborn: its last ')]
        assert tail and '[supervisor]   ready' in lines[lines.index(tail[0]):], lines
        assert '[supervisor] polite exited with code 0' in lines
        assert supervisor.deaths == []

    def test_a_node_that_hangs_after_delivering_its_messages_is_killed_not_failed(self):
        # As a node of the suite whose middleware hangs in its teardown, after the flush.
        hangs = _python('import faulthandler, signal, time\n'
                        'faulthandler.register(signal.SIGUSR1, all_threads=True)\n'
                        'stop = []\n'
                        'signal.signal(signal.SIGINT, lambda *a: stop.append(1))\n'
                        'print("ready", flush=True)\n'
                        'while not stop: time.sleep(0.01)\n'
                        f'print("[INFO] [n]: {suite.RELEASING_MARK} (...)", flush=True)\n'
                        'def teardown():\n time.sleep(60)\n'
                        'teardown()')
        lines = []
        supervisor = Supervisor({'nv/sim_backend': hangs}, grace_s=30.0,
                                echo=lambda p, line: lines.append(f'[{p}] {line}'))
        with supervisor:
            _poll_until(supervisor, lambda: '[nv/sim_backend] ready' in lines, lines)
            started = time.monotonic()
            assert supervisor.stop() == 0, lines
        assert time.monotonic() - started < 3.0 + 5.0        # RELEASE_GRACE_S, not the grace
        said = [line for line in lines if line.startswith('[supervisor] nv/sim_backend')]
        assert any('delivered its messages but did not exit' in line for line in said), said
        assert any('in teardown' in line for line in lines), lines     # its stack
        assert supervisor.summary() == 'every node stopped cleanly'

    def test_nodes_stop_in_two_stages_the_recorders_last(self):
        # Each stand-in prints 'bye' on SIGINT, the others 0.3 s later than the recorders: the
        # recorders' come last only if their SIGINT waits for the others' exit.
        def node(delay):
            return _python('import time\ntry:\n print("ready", flush=True); time.sleep(60)\n'
                           f'except KeyboardInterrupt:\n time.sleep({delay}); '
                           'print("bye", flush=True)')
        names = ['nv0/recorder', 'nv0/sequencer', 'nv1/estimator', 'nv0/estimator',
                 'nv1/sim_backend', 'nv0/sim_backend', 'nv1/recorder']
        lines = []
        supervisor = Supervisor({name: node(0 if 'recorder' in name else 0.3)
                                 for name in names}, grace_s=5.0,
                                echo=lambda p, line: lines.append((p, line)))
        with supervisor:
            _poll_until(supervisor, lambda: sum(line == 'ready' for _, line in lines)
                        == len(names), lines)
            assert supervisor.stop() == 0
        byes = [p.split('/')[1] for p, line in lines if line == 'bye']
        assert sorted(byes[:5]) == ['estimator'] * 2 + ['sequencer'] + ['sim_backend'] * 2
        assert byes[5:] == ['recorder'] * 2, lines
        roles = ('nv/pulse_streamer', 'nv/sim_backend', 'a/estimator', 'nv/sequencer',
                 'nv/recorder', 'other')
        assert [suite.stop_stage(name) for name in roles] == [0, 0, 0, 0, 1, 0]
        assert suite.RELEASING_MARK == node_runtime.RELEASING

    def test_nodes_stop_on_sigint_even_if_the_supervisor_ignores_it(self):
        # A background job of a non-interactive shell, or a process whose SIGINT an earlier
        # in-process run_node left ignored: the nodes must still get SIGINT's default.
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            lines = []
            polite = _python('import time\ntry:\n print("ready", flush=True); time.sleep(60)\n'
                             'except KeyboardInterrupt:\n pass')
            supervisor = Supervisor({'polite': polite}, grace_s=5.0,
                                    echo=lambda p, line: lines.append(f'[{p}] {line}'))
            with supervisor:
                _poll_until(supervisor, lambda: '[polite] ready' in lines, lines)
                assert supervisor.stop() == 0
        finally:
            signal.signal(signal.SIGINT, previous)
        assert '[supervisor] polite exited with code 0' in lines, lines

    def test_respawn_uses_the_respawn_command_line(self):
        lines = []
        supervisor = Supervisor({'x': _python('import sys; print(sys.argv[1:]); sys.exit(3)')
                                 + ['first']}, respawn=True, respawn_delay_s=0.0,
                                respawn_argv=lambda argv, n: argv[:-1] + [f'again{n}'],
                                echo=lambda p, line: lines.append(f'[{p}] {line}'))
        supervisor.start()
        deadline = time.monotonic() + 30
        while len(supervisor.deaths) < 3 and time.monotonic() < deadline:
            supervisor.poll(0.1)
        supervisor.stop()
        assert [d.describe() for d in supervisor.deaths[:3]] == ['exit code 3'] * 3
        assert [line for line in lines if line.startswith('[x]')][:3] == [
            "[x] ['first']", "[x] ['again1']", "[x] ['again2']"]
        assert supervisor.restarts['x'] >= 2 and supervisor.exit_code == 1
