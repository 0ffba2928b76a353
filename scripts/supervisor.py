#!/usr/bin/env python3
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
Start the suite's node executables as processes: the pip-only stand-in for ``ros2 launch``.

``ros2 launch nv_sequencer nv_suite.launch.py`` needs the launch packages, which PyPI does not
carry. This supervisor starts the same three executables (found through the ament index, where
``ros2 run`` looks), with the same parameter file and namespace, prefixes their output with
their names, and after ``--duration`` seconds (or on Ctrl-C / SIGTERM) stops them with SIGINT,
then SIGKILL after a grace period. It exits non-zero if a node exits before it is asked to,
or does not exit cleanly when asked.
"""

import argparse
import os
from pathlib import Path
import selectors
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional, Tuple

NODES: Tuple[Tuple[str, str], ...] = (
    ('nv_sequencer', 'sequencer'),
    ('nv_sim_backend', 'sim_backend'),
    ('nv_estimator', 'estimator'),
)


def executable_path(package: str, executable: str) -> Path:
    """Path where ``ros2 run <package> <executable>`` finds the executable."""
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(package)) / 'lib' / package / executable


def default_params_file() -> Path:
    """Return the suite's parameter file, as installed by nv_sequencer."""
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory('nv_sequencer')) / 'config' / 'nv_suite.yaml'


class Supervisor:
    """Runs a set of node processes and relays their output."""

    def __init__(self, commands: Dict[str, List[str]], grace_s: float) -> None:
        self.commands = commands
        self.grace_s = grace_s
        self.processes: Dict[str, subprocess.Popen] = {}
        self._selector = selectors.DefaultSelector()
        self._stop_requested = False

    def start(self) -> None:
        for name, argv in self.commands.items():
            process = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, start_new_session=True,
                                       env=dict(os.environ, PYTHONUNBUFFERED='1'))
            self.processes[name] = process
            self._selector.register(process.stdout, selectors.EVENT_READ, name)
            print(f'[supervisor] started {name} (pid {process.pid}): {" ".join(argv)}',
                  flush=True)

    def request_stop(self, *_: object) -> None:
        self._stop_requested = True

    def _relay(self, timeout: float) -> None:
        for key, _ in self._selector.select(timeout):
            line = key.fileobj.readline()
            if not line:
                self._selector.unregister(key.fileobj)
                continue
            print(f'[{key.data}] {line.decode(errors="replace").rstrip()}', flush=True)

    def run(self, duration_s: Optional[float]) -> int:
        """Relay output until the duration is over or a stop is requested; then stop all."""
        deadline = None if duration_s is None else time.monotonic() + duration_s
        early = []
        while not self._stop_requested:
            if deadline is not None and time.monotonic() >= deadline:
                break
            self._relay(0.1)
            early = [name for name, p in self.processes.items() if p.poll() is not None]
            if early:
                print(f'[supervisor] exited early: {", ".join(early)}', flush=True)
                break
        return self.stop(early)

    def stop(self, early: List[str]) -> int:
        for process in self.processes.values():
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        deadline = time.monotonic() + self.grace_s
        while time.monotonic() < deadline and any(
                p.poll() is None for p in self.processes.values()):
            self._relay(0.1)
        failed = list(early)
        for name, process in self.processes.items():
            if process.poll() is None:
                print(f'[supervisor] {name} ignored SIGINT for {self.grace_s} s: killing it',
                      flush=True)
                process.kill()
                process.wait()
                failed.append(name)
            elif process.returncode != 0 and name not in failed:
                failed.append(name)
        while self._selector.get_map():
            self._relay(0.1)
        for name, process in self.processes.items():
            print(f'[supervisor] {name} exited with code {process.returncode}', flush=True)
        return 1 if failed else 0


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--duration', type=float, default=None,
                        help='seconds to run (default: until Ctrl-C or SIGTERM)')
    parser.add_argument('--namespace', default='/nv', help='sensor namespace (default /nv)')
    parser.add_argument('--params-file', type=Path, default=None,
                        help='ROS parameter file (default: nv_sequencer/config/nv_suite.yaml)')
    parser.add_argument('--grace', type=float, default=10.0,
                        help='seconds between SIGINT and SIGKILL (default 10)')
    args = parser.parse_args(argv)
    params_file = args.params_file or default_params_file()
    commands = {
        executable: [str(executable_path(package, executable)), '--ros-args',
                     '-r', f'__ns:={args.namespace}', '--params-file', str(params_file)]
        for package, executable in NODES
    }
    supervisor = Supervisor(commands, args.grace)
    signal.signal(signal.SIGINT, supervisor.request_stop)
    signal.signal(signal.SIGTERM, supervisor.request_stop)
    supervisor.start()
    return supervisor.run(args.duration)


if __name__ == '__main__':
    sys.exit(main())
