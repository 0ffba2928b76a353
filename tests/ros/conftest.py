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
Harness for multi-process ROS 2 tests.

Fixtures:

``ros_domain``
    A ``ROS_DOMAIN_ID`` leased for this test only (unique across every pytest process of the
    machine, through lock files), with localhost-only discovery. Parallel tests (pytest-xdist,
    or two test runs at once) never share a domain, so they never see each other's traffic.
``ros_domain_factory``
    More leased domains, for tests that need several (e.g. the isolation test).
``ros_processes``
    Starts node executables (found through the ament index, where ``ros2 run`` looks) as real
    processes in the test's domain; their output goes to log files that are attached to the
    report of a failed test. At teardown every process still running gets SIGINT, then SIGKILL
    after a grace period; Fast DDS shared-memory segments left by killed processes are cleaned.
``ros_probe``
    An in-process rclpy node in the test's domain (its own ``rclpy.Context``), with waits that
    spin until a condition holds or a timeout expires (no fixed sleeps).
``ros_probe_factory``
    A probe in another domain.
``run_suite``
    Starts ``nv-suite`` (``suite_run.SuiteRun``) with the given arguments in the test's
    domain, its waits spinning the probe; stopped at the end of the test.
``ros_context``
    An initialised ``rclpy.Context`` in the test's domain, to make a node in-process (e.g. to
    call its callbacks directly).

Helper modules of the tests sit beside this file (``mcap_read``: reading recordings back;
``suite_run``: ``nv-suite`` as a child process);
this directory is put on ``sys.path`` so that the test modules import them.
"""

import fcntl
import gc
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import tempfile
import time
from typing import Callable, Dict, List, Optional

import pytest

# The helper modules beside this file (the test modules import them; --import-mode=importlib
# does not put test directories on sys.path).
if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))

#: Domains handed out to tests: 0 (the default a developer uses) and ids above 101 (whose Fast
#: DDS ports fall in the ephemeral range) are never used.
DOMAIN_IDS = range(60, 102)
LOCK_DIR = Path(tempfile.gettempdir()) / 'nv-ros-test-domains'
#: Seconds a process gets to exit after SIGINT before it is killed.
GRACE_S = 10.0
#: Default timeout of every wait, in seconds.
TIMEOUT_S = 20.0
#: A service request without a reply after this long is sent again (see Probe.call).
RESEND_S = 2.0

ENVIRONMENT = {
    'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
    'PYTHONUNBUFFERED': '1',
    'RCUTILS_COLORIZED_OUTPUT': '0',
    'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
}


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.ros)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    group = getattr(item, '_nv_process_group', None)
    if group is not None and report.failed:
        for title, text in group.logs():
            report.sections.append((f'log of {title}', text))


@pytest.fixture(scope='session', autouse=True)
def _ros_test_environment():
    """Localhost-only discovery for this process too; shared memory cleaned at the end."""
    saved = {key: os.environ.get(key) for key in ENVIRONMENT}
    os.environ.update(ENVIRONMENT)
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    yield
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
    clean_shared_memory()


def clean_shared_memory() -> str:
    """
    Remove the Fast DDS shared-memory segments and ports that no live process uses.

    A process killed with SIGKILL leaves its segments in /dev/shm; ``fastdds shm clean``
    (shipped with the Fast DDS wheel) removes those of dead processes only. Returns its report.
    """
    fastdds = Path(sys.executable).parent / 'fastdds'
    if not fastdds.exists():
        return ''
    done = subprocess.run([str(fastdds), 'shm', 'clean'], capture_output=True, text=True,
                          timeout=60, check=False)
    return done.stdout


class DomainLease:
    """A ROS domain id held for one test (an exclusive lock on a file per id)."""

    def __init__(self) -> None:
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        ids = list(DOMAIN_IDS)
        random.Random(os.getpid() ^ time.monotonic_ns()).shuffle(ids)
        for domain_id in ids:
            handle = open(LOCK_DIR / f'{domain_id}.lock', 'w')
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            self.domain_id = domain_id
            self._handle = handle
            return
        raise RuntimeError(f'no free ROS domain id in {DOMAIN_IDS}')

    @property
    def env(self) -> Dict[str, str]:
        """Environment of a process in this domain."""
        env = dict(os.environ)
        env.update(ENVIRONMENT)
        env.pop('ROS_LOCALHOST_ONLY', None)
        env['ROS_DOMAIN_ID'] = str(self.domain_id)
        return env

    def release(self) -> None:
        """Give the domain id back."""
        if self._handle is not None:
            fcntl.flock(self._handle, fcntl.LOCK_UN)
            self._handle.close()
            self._handle = None

    def __repr__(self) -> str:
        return f'DomainLease({self.domain_id})'


@pytest.fixture
def ros_domain_factory():
    leases = []

    def lease() -> DomainLease:
        leases.append(DomainLease())
        return leases[-1]

    yield lease
    for held in leases:
        held.release()


@pytest.fixture
def ros_domain(ros_domain_factory) -> DomainLease:
    return ros_domain_factory()


def executable_path(package: str, executable: str) -> Path:
    """Where ``ros2 run <package> <executable>`` finds the executable (ament index)."""
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(package)) / 'lib' / package / executable


class NodeProcess:
    """A node executable running as a child process, its output in a log file."""

    def __init__(self, name: str, argv: List[str], env: Dict[str, str], log_path: Path):
        self.name = name
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, 'wb')
        self.popen = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL,
                                      stdout=self._log, stderr=subprocess.STDOUT,
                                      start_new_session=True)
        self.killed = False

    @property
    def returncode(self) -> Optional[int]:
        return self.popen.poll()

    def log(self) -> str:
        """Everything the process printed so far."""
        return self.log_path.read_text(encoding='utf-8', errors='replace')

    def wait_for_log(self, text: str, timeout: float = TIMEOUT_S) -> None:
        """Wait until ``text`` appears in the output (fails early if the process exits)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log():
                return
            if self.returncode is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f'{self.name}: {text!r} not in its output after {timeout} s '
                             f'(exit code {self.returncode}):\n{self.log()}')

    def stop(self, sig: int = signal.SIGINT, grace: float = GRACE_S) -> int:
        """Send ``sig``, wait up to ``grace`` seconds, then SIGKILL; return the exit code."""
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
            self.killed = self.killed or sig == signal.SIGKILL
            try:
                self.popen.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                self.killed = True
                self.popen.kill()
                self.popen.wait(timeout=grace)
        self._log.close()
        return self.popen.returncode


class ProcessGroup:
    """The node processes of one test."""

    def __init__(self, domain: DomainLease, log_dir: Path) -> None:
        self.domain = domain
        self.log_dir = log_dir
        self.processes: List[NodeProcess] = []

    def start(self, package: str, executable: str, *ros_args: str,
              name: Optional[str] = None, env: Optional[Dict[str, str]] = None,
              domain: Optional[DomainLease] = None) -> NodeProcess:
        """
        Start ``ros2 run <package> <executable> --ros-args <ros_args>`` as a process.

        ``domain`` defaults to the test's domain; ``env`` adds environment variables.
        """
        path = executable_path(package, executable)
        assert path.is_file(), f'{path} is missing: is the workspace built?'
        argv = [str(path)]
        if ros_args:
            argv += ['--ros-args', *ros_args]
        full_env = (domain or self.domain).env
        full_env.update(env or {})
        name = name or f'{package}/{executable}'
        log_path = self.log_dir / f'{len(self.processes):02d}-{name.replace("/", "_")}.log'
        process = NodeProcess(name, argv, full_env, log_path)
        self.processes.append(process)
        return process

    def start_python(self, script: Path, *args: str, name: str,
                     domain: Optional[DomainLease] = None) -> NodeProcess:
        """Start a helper Python script of the tests as a process in the test's domain."""
        argv = [sys.executable, str(script), *args]
        log_path = self.log_dir / f'{len(self.processes):02d}-{name}.log'
        process = NodeProcess(name, argv, (domain or self.domain).env, log_path)
        self.processes.append(process)
        return process

    def logs(self):
        return [(f'{p.name} (exit code {p.returncode})', p.log()) for p in self.processes]

    def stop_all(self) -> None:
        for process in self.processes:
            if process.popen.poll() is None:
                process.popen.send_signal(signal.SIGINT)
        for process in self.processes:
            process.stop()
        if any(p.killed for p in self.processes):
            clean_shared_memory()


@pytest.fixture
def ros_processes(request, ros_domain, tmp_path):
    group = ProcessGroup(ros_domain, tmp_path)
    request.node._nv_process_group = group
    yield group
    group.stop_all()


class Inbox:
    """Messages received by a probe subscription."""

    def __init__(self) -> None:
        self.messages: list = []

    def __call__(self, msg) -> None:
        self.messages.append(msg)

    def __len__(self) -> int:
        return len(self.messages)


class Probe:
    """An rclpy node of the test process in a given domain (its own context)."""

    def __init__(self, domain: DomainLease, name: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.domain = domain
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain.domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def subscribe(self, msg_type, topic: str, qos: int = 10) -> Inbox:
        """Subscribe to ``topic``; received messages collect in the returned inbox."""
        inbox = Inbox()
        self.node.create_subscription(msg_type, topic, inbox, qos)
        return inbox

    def publisher(self, msg_type, topic: str, qos: int = 10):
        return self.node.create_publisher(msg_type, topic, qos)

    def spin_until(self, condition: Callable[[], bool], timeout: float = TIMEOUT_S,
                   what: str = 'condition') -> None:
        """Spin the probe until ``condition()`` is true; fail after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        """Spin for a fixed time (only to show that something does *not* happen)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def wait_for_messages(self, inbox: Inbox, count: int = 1, timeout: float = TIMEOUT_S,
                          what: str = 'messages') -> list:
        self.spin_until(lambda: len(inbox) >= count, timeout, f'{count} {what}')
        return inbox.messages

    def publish_until_received(self, publisher, msg, inbox: Inbox, timeout: float = TIMEOUT_S,
                               period: float = 0.25, what: str = 'the message') -> list:
        """
        Publish ``msg`` every ``period`` seconds until ``inbox`` receives something.

        Discovery is asynchronous: a subscriber that a publisher sees may not see it yet, so
        the first message can be lost. Republishing makes the wait independent of that.
        """
        deadline = time.monotonic() + timeout
        while not inbox.messages:
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout} s waiting for {what}')
            publisher.publish(msg)
            end = time.monotonic() + period
            while not inbox.messages and time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.05)
        return inbox.messages

    def wait_for_subscribers(self, publisher, count: int = 1,
                             timeout: float = TIMEOUT_S) -> None:
        self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout,
                        f'{count} subscriber(s) of {publisher.topic_name}')

    def wait_for_publishers(self, topic: str, count: int = 1,
                            timeout: float = TIMEOUT_S) -> None:
        self.spin_until(lambda: self.node.count_publishers(topic) >= count, timeout,
                        f'{count} publisher(s) of {topic}')

    def call(self, srv_type, name: str, request, timeout: float = TIMEOUT_S,
             resend_s: float = RESEND_S):
        """
        Call service ``name`` once it is available; return the response.

        ``service_is_ready()`` only says that the server's request reader is matched: a request
        sent before the server has also matched the client's reply reader can have its reply
        dropped (a known race of ROS 2 services on a fresh client). The request is therefore
        sent again every ``resend_s`` seconds until a reply arrives or ``timeout`` expires;
        use it for idempotent services only (parameters, state queries).
        """
        client = self.node.create_client(srv_type, name)
        try:
            self.spin_until(client.service_is_ready, timeout, f'service {name}')
            deadline = time.monotonic() + timeout
            while True:
                future = client.call_async(request)
                window = min(resend_s, max(0.0, deadline - time.monotonic()))
                try:
                    self.spin_until(future.done, window, f'the response of {name}')
                    return future.result()
                except AssertionError:
                    client.remove_pending_request(future)
                    if time.monotonic() >= deadline:
                        raise AssertionError(f'timed out after {timeout} s waiting for the '
                                             f'response of {name}') from None
        finally:
            self.node.destroy_client(client)

    def node_names(self) -> List[str]:
        """Fully qualified names of the nodes visible in the probe's domain."""
        return [ns.rstrip('/') + '/' + name
                for name, ns in self.node.get_node_names_and_namespaces()]

    def wait_for_node(self, fully_qualified_name: str, timeout: float = TIMEOUT_S) -> None:
        self.spin_until(lambda: fully_qualified_name in self.node_names(), timeout,
                        f'node {fully_qualified_name}')

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        self.context.try_shutdown()


@pytest.fixture
def ros_probe_factory():
    probes = []

    def make(domain: DomainLease, name: str = 'nv_test_probe') -> Probe:
        probes.append(Probe(domain, name))
        return probes[-1]

    yield make
    for probe in probes:
        probe.close()


@pytest.fixture
def ros_probe(ros_probe_factory, ros_domain) -> Probe:
    return ros_probe_factory(ros_domain)


@pytest.fixture
def ros_context(ros_domain):
    """Yield an initialised ``rclpy.Context`` in the test's domain (for in-process nodes)."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain.domain_id)
    yield context
    # A node whose constructor raised (the invalid-parameter tests) is kept alive by the
    # reference cycle of the caught exception's traceback; until it is collected its
    # participant stays in the domain, and the next test that leases the domain id sees its
    # name (seen as '/nv/nv_sequencer' in another test's graph). Collect it before the lease
    # is released.
    gc.collect()
    context.try_shutdown()
    gc.collect()


@pytest.fixture
def ros_executable():
    """``executable_path(package, executable)``: where ``ros2 run`` finds an executable."""
    return executable_path


@pytest.fixture
def ros_clean_shared_memory():
    """``clean_shared_memory()``: run ``fastdds shm clean``, return its report."""
    return clean_shared_memory


@pytest.fixture
def run_suite(ros_domain, ros_probe, tmp_path):
    """Start ``nv-suite`` with the given arguments in the test's domain (closed at the end)."""
    from suite_run import SuiteRun
    runs = []

    def start(*args: str) -> SuiteRun:
        runs.append(SuiteRun(tmp_path, ros_domain.env, *args, probe=ros_probe))
        return runs[-1]

    yield start
    for run in runs:
        run.close()
