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
nv-suite: start the suite's nodes as processes, the pip-only stand-in for ``ros2 launch``.

``ros2 launch nv_bringup nv_suite.launch.py`` needs the launch packages, which PyPI does not
carry. ``nv-suite`` starts the same node executables (where ``ros2 run`` finds them), with the
same parameter files, both built from :data:`nv_bringup.suite.SUITE`: per sensor namespace a
sequencer, a simulated backend, an estimator and a recorder, all on one ``ROS_DOMAIN_ID``.
``--backend pulse_streamer`` puts the Pulse Streamer driver in place of the simulated backend;
it is a managed (lifecycle) node, started unconfigured: after each start of it the supervisor
runs ``python -m nv_bridge.lifecycle up /<ns>/nv_pulse_streamer`` (configure, then activate, as
the launch file's lifecycle events do), and says ``... is active``; if that fails the suite
stops (exit code 1), as for a node that died.
``--live`` adds to each stack the live view (``nv-live``: its topics over the Foxglove WebSocket
protocol, for the Foxglove app, on ``--live-address``:``--live-port``, default 127.0.0.1:8765;
the stack i of several on port + i).
Discovery stays on this host: every node gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
unless the environment sets that variable or ``--discovery-range`` asks for another range.

Several sensors: ``--sensors K`` starts K independent stacks in the namespaces nv0 ... nv<K-1>
(or name them with a repeated ``--namespace``), ONE RECORDER PER SENSOR: the bag of namespace
NS is DIR/NS (``--record DIR``, default ``recordings/<UTC time>``; ``--no-record``: none). Each
recorder records its namespace's topics and the global ``/diagnostics``.

Each node's output (stdout and stderr) is relayed line by line, prefixed ``[<ns>/<role>]``; the
supervisor's own lines are prefixed ``[supervisor]``; when a node dies or stops uncleanly its
last lines are repeated as the supervisor's (``nv-demo --quiet`` shows them). After
``--duration`` seconds, or on SIGINT (Ctrl-C) or SIGTERM, the nodes get SIGINT, and SIGKILL if
they have not exited after ``--grace`` seconds: every node but the recorders first, then the
recorders, which so record everything the others published until they stopped (``ros2 launch``
stops every node at once). A node that did not exit is first sent SIGUSR1, on which the suite's
nodes write the stack of each of their threads (``faulthandler``), repeated as the supervisor's
lines. A node that has logged that its messages are delivered (``releasing ROS resources``,
after its flush) but then does not exit within 3 s (a hang of the middleware in its teardown:
nothing is lost) is killed the same way and reported, and does not count as an unclean stop.

A node that exits on its own is reported (exit code, or the signal that killed it). Without
``--respawn`` that stops the whole suite (fail fast: a stack with a dead node measures
nothing; launch's ``on_exit=Shutdown()``). With ``--respawn`` the node is started again after
``--respawn-delay`` seconds, each time it dies (launch's ``respawn=True``); a restarted recorder
writes a new bag, DIR/NS.1, DIR/NS.2, ... (the recorder refuses an existing, non-empty output
directory, and the bag written before the crash stays as it was: readable, and repairable with
``nv-replay repair``).

Exit code: 0 if every node ran until it was asked to stop and then exited with code 0; 1 if a
node died (even when it was respawned: a crash is a fault to notice) or did not stop cleanly
(non-zero exit code, or killed after the grace period); 2 for bad options or a missing
executable (is the workspace built and sourced?).
"""

import argparse
import collections
import ctypes
from dataclasses import dataclass
import datetime
import ipaddress
import os
from pathlib import Path
import selectors
import signal
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Deque, Dict, List, Mapping, Optional, Sequence, Tuple

from nv_bringup import suite

#: Prefix of the supervisor's own lines.
SELF = 'supervisor'
#: Longest wait of one step of :meth:`Supervisor.run` [s].
STEP_S = 0.1
#: Longest wait for the stack dump of a node that did not stop (SIGUSR1) [s].
DUMP_WAIT_S = 3.0
#: ... and it is over once nothing more came for this long [s] (a loaded machine writes the
#: dump of several threads in pieces).
DUMP_QUIET_S = 0.3
#: Longest wait for a node that has delivered its messages to release its resources [s].
RELEASE_GRACE_S = 3.0
#: Lines of each node's output kept, and repeated when it exits uncleanly.
TAIL_LINES = 20
#: Environment variables every node gets unless the environment sets them (discovery on this
#: host: ``nv_bringup.suite.discovery_range``).
NODE_ENVIRONMENT = {
    'PYTHONUNBUFFERED': '1',
    'RCUTILS_COLORIZED_OUTPUT': '0',
    'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
    suite.DISCOVERY_RANGE_VARIABLE: suite.DEFAULT_DISCOVERY_RANGE,
}
#: Exit codes of nv-suite.
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
_PR_SET_PDEATHSIG = 1
try:                                     # loaded here: the child only calls it (after fork)
    _LIBC: Any = ctypes.CDLL(None, use_errno=True)
except OSError:                          # pragma: no cover (not Linux)
    _LIBC = None


def default_echo(prefix: str, line: str) -> None:
    """Print one relayed line: ``[prefix] line``."""
    print(f'[{prefix}] {line}', flush=True)


def _describe(returncode: int) -> str:
    if returncode < 0:
        try:
            return f'killed by {signal.Signals(-returncode).name}'
        except ValueError:
            return f'killed by signal {-returncode}'
    return f'exit code {returncode}'


@dataclass(frozen=True)
class Death:
    """One unexpected exit of a node: its name, pid and exit code (negative: a signal)."""

    name: str
    pid: int
    returncode: int

    def describe(self) -> str:
        """Return ``'exit code 3'`` or ``'killed by SIGKILL'``."""
        return _describe(self.returncode)


def _die_with_parent() -> None:
    # Linux: the node gets SIGTERM if the supervisor dies (even by SIGKILL), so that no node
    # is orphaned. Best effort: ignored where prctl is missing.
    prctl = getattr(_LIBC, 'prctl', None)
    if prctl is not None:
        prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
    # An ignored SIGINT or SIGTERM survives exec: a supervisor started as a background job of
    # a non-interactive shell (SIGINT ignored), or from a process that ignores them, would pass
    # that on and its nodes would never stop on SIGINT. Back to the default (libc signal(),
    # after the fork: no Python handler can run here).
    libc_signal = getattr(_LIBC, 'signal', None)
    if libc_signal is not None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            libc_signal(int(sig), 0)        # SIG_DFL


class _Child:
    """A started node process and the unfinished line of its output."""

    def __init__(self, name: str, argv: List[str], env: Mapping[str, str]) -> None:
        self.name = name
        self.argv = argv
        self.popen = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, env=dict(env),
                                      start_new_session=True, preexec_fn=_die_with_parent)
        self.fd = self.popen.stdout.fileno()
        os.set_blocking(self.fd, False)
        self.partial = b''
        self.open = True
        self.stopping = False
        self.reported = False
        self.captured: Optional[List[str]] = None   # lines kept while a stack is dumped
        self.tail: Deque[str] = collections.deque(maxlen=TAIL_LINES)
        self.released_at: Optional[float] = None    # when it said suite.RELEASING_MARK
        self.hung_releasing = False

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the node's process group (its own session)."""
        try:
            os.killpg(self.popen.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


class Supervisor:
    """
    Runs node processes, relays their output, reports and (if asked) restarts dead ones.

    ``commands`` maps a name (the prefix of the node's lines, e.g. ``'nv/estimator'``) to a
    command line, started in this order. ``env`` is the environment of every node (default:
    this process's). A node that dies is reported; with ``respawn`` it is started again after
    ``respawn_delay_s`` with ``respawn_argv(argv, restart)`` (default
    :func:`nv_bringup.suite.respawn_argv`: a new output directory for the recorder).
    :meth:`stop` stops the nodes in the stages of ``stop_stage(name)`` (default
    :func:`nv_bringup.suite.stop_stage`: along the data flow, the recorders last), one stage
    after the other, each node given ``grace_s`` from its SIGINT.
    """

    def __init__(self, commands: Mapping[str, Sequence[str]], *,
                 env: Optional[Mapping[str, str]] = None, grace_s: float = 10.0,
                 respawn: bool = False, respawn_delay_s: float = 1.0,
                 echo: Callable[[str, str], None] = default_echo,
                 respawn_argv: Callable[[List[str], int], List[str]] = suite.respawn_argv,
                 stop_stage: Callable[[str], int] = suite.stop_stage,
                 bring_up: Callable[[str], Optional[List[str]]] = suite.bring_up_argv
                 ) -> None:
        if not commands:
            raise ValueError('no commands to supervise')
        self._commands = {name: list(argv) for name, argv in commands.items()}
        self._env = dict(os.environ if env is None else env)
        for key, value in NODE_ENVIRONMENT.items():
            self._env.setdefault(key, value)
        self.grace_s = grace_s
        self.respawn = respawn
        self.respawn_delay_s = respawn_delay_s
        self._echo = echo
        self._respawn_argv = respawn_argv
        self._stop_stage = stop_stage
        self._bring_up = bring_up
        self._helpers: Dict[str, _Child] = {}       # a managed node's bring-up, by node
        self.deaths: List[Death] = []
        self.restarts: Dict[str, int] = dict.fromkeys(self._commands, 0)
        self._children: Dict[str, _Child] = {}
        self._streams: Dict[int, _Child] = {}
        self._due: Dict[str, float] = {}
        self._selector = selectors.DefaultSelector()
        self._started = False
        self._stopped = False
        self._stopping = False
        self._unclean: List[str] = []
        self._stop_requested = False

    # -- the public interface ---------------------------------------------------------------

    @property
    def names(self) -> Tuple[str, ...]:
        """Return the names of the commands, in start order."""
        return tuple(self._commands)

    @property
    def stop_requested(self) -> bool:
        """Return whether :meth:`request_stop` was called."""
        return self._stop_requested

    @property
    def exit_code(self) -> int:
        """Return 0 if no node died and every stopped node exited with code 0, else 1."""
        return EXIT_FAILED if self.deaths or self._unclean else EXIT_OK

    def pid(self, name: str) -> Optional[int]:
        """Return the pid of the running process of ``name`` (None while it is not running)."""
        child = self._children.get(name)
        if child is None or child.popen.poll() is not None:
            return None
        return child.popen.pid

    def argv(self, name: str) -> List[str]:
        """Return the command line of the current (or last) start of ``name``."""
        child = self._children.get(name)
        return list(child.argv if child is not None else self._commands[name])

    def request_stop(self, *_: Any) -> None:
        """Ask :meth:`run` to stop at its next step (safe in a signal handler)."""
        self._stop_requested = True

    def start(self) -> None:
        """Start every command."""
        if self._started:
            raise RuntimeError('the supervisor was already started')
        self._started = True
        for name, argv in self._commands.items():
            self._spawn(name, argv, 'started')

    def poll(self, timeout_s: float) -> List[str]:
        """
        Relay output for up to ``timeout_s``, then look for nodes that died; return them.

        A death is reported and recorded in :attr:`deaths`; with ``respawn`` the node's restart
        is scheduled, and restarts that are due are made.
        """
        self._relay(timeout_s)
        died = []
        for name, child in list(self._children.items()):
            if child.stopping or child.reported or child.popen.poll() is None:
                continue
            child.reported = True
            self._drain(child)
            death = Death(name, child.popen.pid, child.popen.returncode)
            self.deaths.append(death)
            died.append(name)
            self._say(f'{name} died ({death.describe()}, pid {death.pid})')
            self._say_tail(child)
            if self.respawn and not self._stopping:
                self._due[name] = time.monotonic() + self.respawn_delay_s
                self._say(f'respawning {name} in {self.respawn_delay_s} s')
        for name, helper in list(self._helpers.items()):
            if helper.reported or helper.popen.poll() is None:
                continue
            if not self._brought_up(helper):
                self._unclean.append(name)      # exit code 1: the node never served
                died.append(name)
        now = time.monotonic()
        for name, due in list(self._due.items()):
            if now >= due and not self._stopping:
                del self._due[name]
                self.restarts[name] += 1
                argv = self._respawn_argv(list(self._commands[name]), self.restarts[name])
                self._spawn(name, argv, 'restarted', f', restart {self.restarts[name]}')
        return died

    def run(self, duration_s: Optional[float] = None, until: Optional[Callable[[], bool]] = None,
            tick: Optional[Callable[[], None]] = None) -> int:
        """
        Run until ``duration_s`` passed, ``until()`` holds, a stop is requested or a node died.

        A death ends the run only without ``respawn``. SIGINT and SIGTERM request the stop while
        this runs (in the main thread). Starts the nodes if needed, calls ``tick()`` after every
        step, and returns :meth:`stop`'s exit code.
        """
        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                handlers[sig] = signal.signal(sig, self.request_stop)
        try:
            if not self._started:
                self.start()
            deadline = None if duration_s is None else time.monotonic() + duration_s
            while not self._stop_requested:
                now = time.monotonic()
                if deadline is not None and now >= deadline:
                    break
                if until is not None and until():
                    break
                step = STEP_S if deadline is None else max(0.0, min(STEP_S, deadline - now))
                if self.poll(step) and not self.respawn:
                    self._say('stopping the suite: a node died or could not be brought up (use '
                              '--respawn to restart a node that dies)')
                    break
                if tick is not None:
                    tick()
            return self.stop()
        finally:
            for sig, handler in handlers.items():
                signal.signal(sig, handler)

    def stop(self) -> int:
        """
        Stop every node: SIGINT, up to ``grace_s`` seconds, then SIGKILL; return the exit code.

        Stage after stage (``stop_stage``): the next stage's nodes get their SIGINT once the
        previous stage's have exited (or been killed).

        The last output of every node is relayed. Returns :attr:`exit_code` (idempotent).
        """
        if self._stopped:
            return self.exit_code
        self._stopping = True
        if self._started:
            self.poll(0.0)                       # deaths until now are deaths, not stops
        self._stopped = True
        self._due.clear()
        for name in list(self._helpers):
            self._end_helper(name)
        live = {name: child for name, child in self._children.items()
                if child.popen.poll() is None}
        if live:
            self._say(f'stopping {len(live)} nodes (SIGINT)')
        for stage in sorted({self._stop_stage(name) for name in live}):
            self._stop_group({name: child for name, child in live.items()
                              if self._stop_stage(name) == stage})
        for name, child in live.items():
            self._drain(child)
            code = child.popen.returncode
            if code != 0 and name not in self._unclean and not child.hung_releasing:
                self._unclean.append(name)
            self._say(f'{name} exited with code {code}' if code >= 0
                      else f'{name} exited: {_describe(code)}')
            if name in self._unclean:
                self._say_tail(child)
        for child in self._children.values():
            if child.open:
                self._close(child)
        self._selector.close()
        return self.exit_code

    def summary(self) -> str:
        """Return one line: clean, or which nodes died and which did not stop cleanly."""
        if self.exit_code == EXIT_OK:
            return 'every node stopped cleanly'
        parts = [f'{d.name} died ({d.describe()})' for d in self.deaths]
        parts += [f'{name} did not stop cleanly' for name in self._unclean]
        return 'FAILED: ' + '; '.join(parts)

    def __enter__(self) -> 'Supervisor':
        self.start()
        return self

    def __exit__(self, *_: Any) -> None:
        self.stop()

    # -- processes and output ---------------------------------------------------------------

    def _say(self, line: str) -> None:
        self._echo(SELF, line)

    def _spawn(self, name: str, argv: List[str], verb: str, note: str = '') -> None:
        previous = self._children.get(name)
        if previous is not None and previous.open:
            self._drain(previous)
            self._close(previous)
        child = self._start_child(name, argv)
        self._children[name] = child
        self._say(f'{verb} {name} (pid {child.popen.pid}{note}): {" ".join(argv)}')
        bring_up = self._bring_up(name)
        if bring_up is not None:                # a managed node: configure + activate it
            self._end_helper(name)
            self._helpers[name] = self._start_child(f'{name} (lifecycle)', bring_up)
            self._say(f'bringing up {name} (configure, activate): {" ".join(bring_up)}')

    def _start_child(self, name: str, argv: List[str]) -> _Child:
        child = _Child(name, argv, self._env)
        self._streams[child.fd] = child
        self._selector.register(child.fd, selectors.EVENT_READ, name)
        return child

    def _brought_up(self, helper: _Child) -> bool:
        """Report a finished bring-up once; return whether it made the node active."""
        helper.reported = True
        self._drain(helper)
        self._close(helper)
        code = helper.popen.returncode
        node = helper.name.rsplit(' ', 1)[0]
        if code == 0:
            self._say(f'{node} is active (configured and activated)')
            return True
        self._say(f'{node} could not be brought up ({_describe(code)}): it stays as it is; '
                  'the node says why on its log and /diagnostics')
        self._say_tail(helper)
        return False

    def _end_helper(self, name: str) -> None:
        helper = self._helpers.pop(name, None)
        if helper is not None and helper.popen.poll() is None:
            helper.signal(signal.SIGKILL)
            helper.popen.wait()
        if helper is not None and helper.open:
            self._close(helper)

    def _stop_group(self, group: Dict[str, _Child]) -> None:
        # SIGINT to every node of the group, up to grace_s for them to exit, then SIGKILL. A
        # node that has logged suite.RELEASING_MARK (its messages delivered) gets at most
        # RELEASE_GRACE_S more: a hang after that loses nothing and is not a failure.
        for child in group.values():
            child.stopping = True
            child.signal(signal.SIGINT)
        deadline = time.monotonic() + self.grace_s

        def due(child: _Child) -> bool:
            now = time.monotonic()
            return now >= deadline or (child.released_at is not None
                                       and now >= child.released_at + RELEASE_GRACE_S)

        while any(c.popen.poll() is None and not due(c) for c in group.values()):
            self._relay(STEP_S)
        for name, child in group.items():
            if child.popen.poll() is not None:
                continue
            if child.released_at is not None:
                child.hung_releasing = True
                self._say(f'{name} delivered its messages but did not exit within '
                          f'{RELEASE_GRACE_S} s of releasing its ROS resources (a hang in the '
                          f'middleware): SIGKILL; nothing it published is lost')
            else:
                self._say(f'{name} did not exit within {self.grace_s} s of SIGINT: SIGKILL')
                self._unclean.append(name)
            self._dump_stacks(child)
            child.signal(signal.SIGKILL)
            child.popen.wait()

    def _say_tail(self, child: _Child) -> None:
        # Its last lines, as the supervisor's (shown even when a node's lines are not).
        if child.tail:
            self._say(f'{child.name}: its last {len(child.tail)} lines:')
            for line in child.tail:
                self._say(f'  {line}')

    def _dump_stacks(self, child: _Child) -> None:
        # SIGUSR1: the node's faulthandler writes its threads' stacks (nv_bridge.node_runtime);
        # repeated as the supervisor's lines, which are shown even when the node's are not.
        child.captured = []
        child.signal(signal.SIGUSR1)
        deadline = time.monotonic() + DUMP_WAIT_S
        quiet_since = None
        while time.monotonic() < deadline and child.open and child.popen.poll() is None:
            before = len(child.captured)
            self._relay(STEP_S)
            if len(child.captured) > before:
                quiet_since = None
            elif before:
                quiet_since = quiet_since or time.monotonic()
                if time.monotonic() - quiet_since >= DUMP_QUIET_S:
                    break                        # the dump came and nothing more follows
        lines, child.captured = child.captured, None
        if lines:
            self._say(f'{child.name}: its threads when it was killed:')
            for line in lines:
                self._say(f'  {line}')

    def _relay(self, timeout_s: float) -> None:
        if not self._streams:
            time.sleep(timeout_s)
            return
        for key, _ in self._selector.select(timeout_s):
            self._read(self._streams[key.fd])

    def _read(self, child: _Child) -> bool:
        """Relay what the child's pipe holds; return False when there was nothing."""
        try:
            data = os.read(child.fd, 65536)
        except BlockingIOError:
            return False
        if not data:
            if child.partial:
                self._echo(child.name, child.partial.decode(errors='replace'))
                child.partial = b''
            self._close(child)
            return False
        lines = (child.partial + data).split(b'\n')
        child.partial = lines.pop()
        for line in lines:
            text = line.decode(errors='replace').rstrip('\r')
            self._echo(child.name, text)
            child.tail.append(text)
            if child.captured is not None:
                child.captured.append(text)
            if child.stopping and child.released_at is None and suite.RELEASING_MARK in text:
                child.released_at = time.monotonic()
        return True

    def _drain(self, child: _Child) -> None:
        while child.open and self._read(child):
            pass
        if child.open and child.partial:
            self._echo(child.name, child.partial.decode(errors='replace'))
            child.partial = b''

    def _close(self, child: _Child) -> None:
        if not child.open:
            return
        child.open = False
        self._streams.pop(child.fd, None)
        try:
            self._selector.unregister(child.fd)
        except (KeyError, ValueError):
            pass
        child.popen.stdout.close()


def suite_commands(namespaces: Sequence[str], record: Optional[Path],
                   extra_params_files: Sequence[Path] = (),
                   overrides: Mapping[str, Mapping[str, Any]] = None, *,
                   backend: str = suite.SIM_BACKEND.role, live: bool = False,
                   live_port: Optional[int] = None, live_address: str = '',
                   roles: Optional[Sequence[str]] = None,
                   compose: Any = False) -> Dict[str, List[str]]:
    """
    Return the command lines of the sensor stacks in ``namespaces``, by name.

    Names are ``<ns>/<role>`` (``'nv0/estimator'``); per namespace the recorder comes first
    (so it is up when the others publish), then the sequencer, the backend and the estimator.
    ``record`` is the recording directory (the bag of namespace ns is
    :func:`nv_bringup.suite.bag_directory` ``(record, ns)``, and each backend gets its start
    gate: :func:`nv_bringup.suite.recording_parameters`); None starts no recorder.
    ``overrides`` maps a role (every namespace) or a name (that namespace only, winning over
    the role's) to parameters set with ``-p``. ``backend`` is the backend's role
    (:data:`nv_bringup.suite.BACKENDS`: ``'sim_backend'``, or ``'pulse_streamer'``, the
    hardware backend). ``live``: each stack's live view too (``<ns>/live``, last), on
    ``live_address``:``live_port`` (:func:`nv_bringup.suite.live_parameters`: of several
    stacks the i-th on port + i). ``roles``: start only these roles of each stack (the
    placement of a stack over hosts: each host starts its roles, the stacks meet on one DDS
    domain; ``record`` still gates the backends when the recorder runs on another host).
    ``compose``: a mode of :data:`nv_bringup.suite.COMPOSE_MODES` (or a flag, True: ``loop``,
    as :func:`nv_bringup.suite.compose_mode` reads it): its roles of each stack (of those
    started) run as one container process, named ``<ns>/<role>+<role>+...``
    (:func:`nv_bringup.suite.container_argv`), where the first of them was.
    """
    overrides = dict(overrides or {})
    paths = [suite.namespace_path(ns) for ns in namespaces]
    if not paths:
        raise suite.SuiteError('expected at least one namespace')
    if len(set(paths)) != len(paths):
        raise suite.SuiteError(f'namespaces repeated: {list(namespaces)}')
    nodes_of_stack = suite.stack(backend, live=live)
    order = [suite.RECORDER] + [n for n in nodes_of_stack if n is not suite.RECORDER]
    nodes = [n for n in order if record is not None or n is not suite.RECORDER]
    commands: Dict[str, List[str]] = {}
    for index, ns in enumerate(paths):
        for node in nodes:
            name = suite.command_key(ns, node.role)
            values: Dict[str, Any] = suite.recording_parameters(node, record is not None)
            if node is suite.RECORDER:
                values[suite.OUTPUT_PARAMETER] = str(suite.bag_directory(record, ns))
            if node is suite.LIVE:
                values.update(suite.live_parameters(index, len(paths), live_port,
                                                    live_address))
            values.update(overrides.get(node.role, {}))
            values.update(overrides.get(name, {}))
            commands[name] = suite.node_argv(node, ns, extra_params_files, values)
    known = {n.role for n in nodes_of_stack}
    unknown = sorted(set(overrides) - known - set(commands))
    if unknown:
        raise suite.SuiteError(f'parameters for nodes that are not started: {unknown} '
                               f'(expected a role of {sorted(known)} or <ns>/<role>)')
    if roles is not None:
        placed = set(roles)
        if not placed or placed - known:
            raise suite.SuiteError(f'--roles: expected roles of the stack {sorted(known)}, got '
                                   f'{sorted(placed)}')
        commands = {name: argv for name, argv in commands.items()
                    if name.rsplit('/', 1)[1] in placed}
        if not commands:
            raise suite.SuiteError(f'--roles {sorted(placed)}: no node to start here')
    return compose_stacks(commands, compose)


def compose_stacks(commands: Mapping[str, List[str]],
                   mode: Any = suite.DEFAULT_COMPOSE) -> Dict[str, List[str]]:
    """
    Return ``commands`` with the composed roles of each namespace as one container.

    The roles of each namespace that :func:`nv_bringup.suite.composed_roles` composes in
    ``mode``, in its order, become one entry ``<ns>/<role>+<role>...`` at the place of the
    first of them in ``commands``.
    """
    stacks: Dict[str, List[str]] = {}
    for name in commands:
        namespace, _, role = name.rpartition('/')
        stacks.setdefault(namespace, []).append(role)
    members = {ns: suite.composed_roles(roles, mode) for ns, roles in stacks.items()}
    out: Dict[str, List[str]] = {}
    for name, argv in commands.items():
        namespace, _, role = name.rpartition('/')
        group = members[namespace]
        if role not in group:
            out[name] = argv
        elif role == group[0]:
            out[f'{namespace}/{suite.GROUP_SEPARATOR.join(group)}'] = suite.container_argv(
                [(suite.spec(r), commands[f'{namespace}/{r}']) for r in group])
    return out


def parse_param(text: str) -> Tuple[str, str, str]:
    """Split ``[ns/]role:name=value`` into (node key, parameter name, value text)."""
    key, colon, assignment = text.partition(':')
    name, equals, value = assignment.partition('=')
    if not colon or not equals or not key or not name:
        raise suite.SuiteError(f'expected [NS/]ROLE:NAME=VALUE, got {text!r}')
    if '/' in key:
        namespace, _, role = key.rpartition('/')
        key = suite.command_key(namespace, role)
    else:
        key = suite.spec(key).role
    return key, name, value


def add_compose_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--compose [MODE]`` / ``--no-compose`` (default ``loop``) to ``parser``."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument('--compose', nargs='?', const=suite.DEFAULT_COMPOSE,
                       default=suite.DEFAULT_COMPOSE, choices=sorted(suite.COMPOSE_MODES),
                       metavar='MODE',
                       help='which nodes of each stack run as one process (nv-container: one '
                       'DDS participant; a crash of one of them restarts them all): loop, '
                       'the sequencer, simulated backend and estimator (the default, also '
                       'of --compose alone); all, the recorder too (the least CPU per batch, '
                       'but a crash of the loop ends the recording); none, a process per node')
    group.add_argument('--no-compose', dest='compose', action='store_const', const='none',
                       help='a process per node (--compose none)')


def add_live_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--live``, ``--live-address`` and ``--live-port`` (nv-suite, nv-demo)."""
    parser.add_argument('--live', action='store_true',
                        help='also start the live view of each stack (nv-live: the topics '
                        'over the Foxglove WebSocket protocol; Foxglove app: Open connection '
                        '-> Foxglove WebSocket -> ws://127.0.0.1:8765)')
    parser.add_argument('--live-address', default='', metavar='IP',
                        help='with --live: the address it listens on (default 127.0.0.1, this '
                        'host only; 0.0.0.0: every interface)')
    parser.add_argument('--live-port', type=int, default=None, metavar='PORT',
                        help=f'with --live: its port (default {suite.LIVE_PORT}; the stack i '
                        'of several on PORT + i; 0: any free port)')


def live_option_error(args: argparse.Namespace) -> str:
    """Return what is wrong with the live options ('' if nothing; the node checks again)."""
    if not args.live and (args.live_port is not None or args.live_address):
        return '--live-port and --live-address need --live'
    if args.live_port is not None and not 0 <= args.live_port <= 65535:
        return f'--live-port: expected a TCP port in [0, 65535], got {args.live_port}'
    if args.live_address:
        try:
            ipaddress.ip_address(args.live_address)
        except ValueError:
            return f'--live-address: expected an IP address such as 127.0.0.1, got ' \
                f'{args.live_address!r}'
    return ''


def _parser() -> argparse.ArgumentParser:
    summary, _, details = __doc__.partition('\n\n')
    parser = argparse.ArgumentParser(
        prog='nv-suite', description=summary.strip() + '\n\n' + details,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help='seconds to run (default: until Ctrl-C or SIGTERM)')
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--namespace', action='append', default=None,
                       help='sensor namespace; repeat for several sensors (default nv)')
    where.add_argument('--sensors', type=int, default=None, metavar='K',
                       help='K sensor stacks in the namespaces nv0 ... nv<K-1>')
    parser.add_argument('--domain-id', type=int, default=None,
                        help="ROS_DOMAIN_ID of every node (default: the environment's)")
    parser.add_argument('--discovery-range', default='', type=str.upper,
                        choices=suite.DISCOVERY_RANGES + ('',), metavar='RANGE',
                        help=f'{suite.DISCOVERY_RANGE_VARIABLE} of every node: '
                        f'{", ".join(suite.DISCOVERY_RANGES)} (default: the environment\'s, '
                        f'else {suite.DEFAULT_DISCOVERY_RANGE})')
    parser.add_argument('--respawn', action='store_true',
                        help='restart a node that dies (default: a death stops the suite)')
    parser.add_argument('--respawn-delay', type=float, default=1.0, metavar='S',
                        help='seconds before a restart (default 1)')
    parser.add_argument('--backend', choices=sorted(suite.BACKENDS),
                        default=suite.SIM_BACKEND.role,
                        help='the backend of every stack: sim_backend (default) or '
                        'pulse_streamer (the Pulse Streamer driver: its config/'
                        'pulse_streamer.yaml, then the suite file; --param '
                        'pulse_streamer:transport=simulated runs it on a simulated '
                        'device)')
    parser.add_argument('--params-file', type=Path, action='append', default=[],
                        help=f'extra parameter file for every node, after {suite.SUITE_PARAMS}'
                        ' (a key /nv2/nv_sim_backend targets one sensor); repeatable')
    parser.add_argument('--param', action='append', default=[], metavar='[NS/]ROLE:NAME=VALUE',
                        help='set a parameter (-p NAME:=VALUE) of a role in every namespace, '
                        'or of one node with NS/; repeatable, e.g. '
                        'nv1/sim_backend:true_temperature_k=306.0')
    record = parser.add_mutually_exclusive_group()
    record.add_argument('--record', type=Path, default=None, metavar='DIR',
                        help='recording directory: one bag per sensor, DIR/<ns> (default '
                        'recordings/<UTC time>)')
    record.add_argument('--no-record', action='store_true', help='start no recorder')
    add_live_options(parser)
    parser.add_argument('--roles', default=None, metavar='ROLE[,ROLE...]',
                        help='start only these roles of each stack, e.g. sequencer,sim_backend '
                        'on a set-up PC and estimator,recorder on the analysis PC (several '
                        'hosts on one ROS_DOMAIN_ID: docs/several_hosts.md; default: all)')
    add_compose_option(parser)
    parser.add_argument('--grace', type=float, default=10.0, metavar='S',
                        help='seconds between SIGINT and SIGKILL at the stop (default 10)')
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of ``nv-suite``."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        parser.error(f'--domain-id: expected 0 ... 232, got {args.domain_id}')
    if args.sensors is not None and args.sensors < 1:
        parser.error(f'--sensors: expected at least 1, got {args.sensors}')
    problem = live_option_error(args)
    if problem:
        parser.error(problem)
    namespaces = (suite.sensor_namespaces(args.sensors) if args.sensors is not None
                  else args.namespace or [suite.DEFAULT_NAMESPACE])
    record = None if args.no_record else (args.record or suite.default_record_dir())
    try:
        overrides: Dict[str, Dict[str, str]] = {}
        for text in args.param:
            key, name, value = parse_param(text)
            overrides.setdefault(key, {})[name] = value
        for path in args.params_file:
            if not path.is_file():
                raise suite.SuiteError(f'--params-file: no file {str(path)!r}')
        commands = suite_commands(namespaces, record, [p.resolve() for p in args.params_file],
                                  overrides, backend=args.backend, live=args.live,
                                  live_port=args.live_port, live_address=args.live_address,
                                  roles=None if args.roles is None else
                                  [r.strip() for r in args.roles.split(',') if r.strip()],
                                  compose=args.compose)
    except (suite.SuiteError, LookupError) as error:
        # LookupError: ament_index_python's PackageNotFoundError (the workspace not sourced).
        print(f'nv-suite: error: {error}', file=sys.stderr)
        return EXIT_USAGE
    missing = [argv[0] for argv in commands.values() if not os.access(argv[0], os.X_OK)]
    if missing:
        print(f'nv-suite: error: not executable: {missing} (is the workspace built?)',
              file=sys.stderr)
        return EXIT_USAGE
    env = dict(os.environ)
    if args.domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(args.domain_id)
    env[suite.DISCOVERY_RANGE_VARIABLE] = suite.discovery_range(os.environ,
                                                                args.discovery_range)
    supervisor = Supervisor(commands, env=env, grace_s=args.grace, respawn=args.respawn,
                            respawn_delay_s=args.respawn_delay)
    started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')
    default_echo(SELF, f'{len(namespaces)} sensor stack(s) {namespaces} on ROS_DOMAIN_ID='
                 f'{env.get("ROS_DOMAIN_ID", "0 (unset)")} '
                 f'({suite.DISCOVERY_RANGE_VARIABLE}={env[suite.DISCOVERY_RANGE_VARIABLE]}), '
                 f'recording to '
                 f'{record if record is not None else "nothing"} ({started})')
    code = supervisor.run(args.duration)
    default_echo(SELF, supervisor.summary())
    return code


if __name__ == '__main__':
    sys.exit(main())
