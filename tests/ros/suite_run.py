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

"""``nv-suite`` as a child process of a test (``SuiteRun``); the ``run_suite`` fixture."""

from pathlib import Path
import re
import signal
import subprocess
import time

from ament_index_python.packages import get_package_prefix

#: Timeout of every wait for the suite [s] (four node processes start in ~3 s).
TIMEOUT_S = 40.0


def nv_suite_path() -> Path:
    """Where ``ros2 run nv_bringup nv-suite`` finds the console script."""
    return Path(get_package_prefix('nv_bringup')) / 'lib' / 'nv_bringup' / 'nv-suite'


class SuiteRun:
    """``nv-suite`` as a child process, its output in a log file; waits spin ``probe``."""

    def __init__(self, tmp_path: Path, env, *args: str, probe=None) -> None:
        self.probe = probe
        self.log_path = tmp_path / 'nv-suite.log'
        self._log = open(self.log_path, 'wb')
        self.popen = subprocess.Popen([str(nv_suite_path()), *args], env=env,
                                      stdin=subprocess.DEVNULL, stdout=self._log,
                                      stderr=subprocess.STDOUT)

    def log(self) -> str:
        return self.log_path.read_text(encoding='utf-8', errors='replace')

    def wait_for_log(self, pattern: str, count: int = 1, timeout: float = TIMEOUT_S,
                     after: str = '') -> list:
        """Wait until ``pattern`` matches ``count`` times (after ``after``); return them."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            text = self.log()
            text = text[text.find(after):] if after in text else ''
            found = re.findall(pattern, text, re.MULTILINE)
            if len(found) >= count:
                return found
            if self.popen.poll() is not None:
                break
            if self.probe is None:
                time.sleep(0.05)
            else:                          # keep receiving while waiting
                self.probe.executor.spin_once(timeout_sec=0.05)
        raise AssertionError(f'{pattern!r} x{count} not in the output after {timeout} s (exit '
                             f'code {self.popen.poll()}):\n{self.log()}')

    def pid(self, name: str, restart: int = 0) -> int:
        verb = 'started' if restart == 0 else 'restarted'
        tail = '' if restart == 0 else f', restart {restart}'
        return int(self.wait_for_log(
            rf'^\[supervisor\] {verb} {re.escape(name)} \(pid (\d+){tail}\)')[0])

    def wait(self, timeout: float = 60.0) -> int:
        try:
            return self.popen.wait(timeout=timeout)
        finally:
            self.close()

    def stop(self, sig: int = signal.SIGINT) -> int:
        self.popen.send_signal(sig)
        return self.wait()

    def close(self) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        self._log.close()
