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
The README's real-ROS path, kept honest.

Every ``ros2 run <package> <executable>`` line of the README names an executable installed where
``ros2 run`` looks for it (``lib/<package>/`` under the package's prefix in the ament index),
every console script of the node packages is documented, and each runs (``--help``). The launch
file starts the same executables as the pip-only supervisor.
"""

import ast
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from ament_index_python.packages import get_package_prefix, get_package_share_directory
import pytest

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / 'README.md').read_text(encoding='utf-8')
NODE_PACKAGES = ('nv_sequencer', 'nv_sim_backend', 'nv_estimator')
DOCUMENTED = sorted(set(re.findall(r'^ros2 run (\w+) (\w+)', README, re.MULTILINE)))
#: Executables that are tools, not nodes of the running suite (the demo does not start them).
TOOLS = {('nv_estimator', 'recorder'), ('nv_estimator', 'play')}


def _console_scripts(package):
    """Return the executables declared in the package's setup.py (console_scripts)."""
    tree = ast.parse((ROOT / 'ros_ws' / 'src' / package / 'setup.py').read_text())
    scripts = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and \
                re.fullmatch(r'\w+ = [\w.]+:\w+', node.value):
            scripts.append(node.value.split(' = ')[0])
    return scripts


def test_readme_documents_every_executable():
    declared = sorted((p, exe) for p in NODE_PACKAGES for exe in _console_scripts(p))
    assert declared
    assert DOCUMENTED == declared


def test_readme_tells_how_to_build_with_colcon():
    assert 'source /opt/ros/jazzy/setup.bash' in README
    assert '\ncolcon build\n' in README
    assert 'ros2 launch nv_sequencer nv_suite.launch.py' in README


@pytest.mark.parametrize('package, executable', DOCUMENTED)
def test_documented_executable_is_where_ros2_run_looks(package, executable):
    prefix = Path(get_package_prefix(package))
    path = prefix / 'lib' / package / executable
    assert path.is_file()
    assert path.stat().st_mode & 0o111
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).exists()
    assert (Path(get_package_share_directory(package)) / 'package.xml').is_file()
    done = subprocess.run([str(path), '--help'], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert f'usage: {executable}' in done.stdout


def test_launch_file_and_supervisor_start_the_documented_nodes():
    share = Path(get_package_share_directory('nv_sequencer'))
    launch = (share / 'launch' / 'nv_suite.launch.py').read_text()
    assert (share / 'config' / 'nv_suite.yaml').is_file()
    sys.path.insert(0, str(ROOT / 'scripts'))
    try:
        import supervisor
    finally:
        sys.path.pop(0)
    assert sorted(supervisor.NODES) == sorted(set(DOCUMENTED) - TOOLS)
    for package, executable in sorted(set(DOCUMENTED) - TOOLS):
        assert f"('{package}', '{executable}')" in launch


def test_demo_supervisor_runs_and_stops_the_nodes(ros_domain, tmp_path):
    # Wait until every node has said it started (no fixed duration: on a loaded machine a node
    # can take seconds to start), then stop the supervisor as Ctrl-C would.
    log_path = tmp_path / 'supervisor.log'
    with open(log_path, 'w') as log:
        supervisor = subprocess.Popen([sys.executable, str(ROOT / 'scripts' / 'supervisor.py'),
                                       '--duration', '300'], env=ros_domain.env, stdout=log,
                                      stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + 90.0
            started = ('sequencer started', 'sim_backend started', 'estimator started')
            while not all(text in log_path.read_text() for text in started):
                assert supervisor.poll() is None, log_path.read_text()
                assert time.monotonic() < deadline, log_path.read_text()
                time.sleep(0.1)
            supervisor.send_signal(signal.SIGTERM)
            returncode = supervisor.wait(timeout=60)
        finally:
            if supervisor.poll() is None:
                supervisor.kill()
                supervisor.wait()
    out = log_path.read_text()
    assert returncode == 0, out
    for executable in ('sequencer', 'sim_backend', 'estimator'):
        assert f'[supervisor] {executable} exited with code 0' in out
