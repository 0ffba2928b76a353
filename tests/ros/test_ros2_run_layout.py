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
import subprocess

from ament_index_python.packages import get_package_prefix, get_package_share_directory
import pytest

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / 'README.md').read_text(encoding='utf-8')
NODE_PACKAGES = ('nv_sequencer', 'nv_sim_backend', 'nv_estimator', 'nv_recording',
                 'nv_pulse_streamer', 'nv_bringup', 'nv_bridge')
DOCUMENTED = sorted(set(re.findall(r'^ros2 run (\w+) ([\w-]+)', README, re.MULTILINE)))
#: Executables that are tools, not nodes of the running suite (the demo does not start them).
TOOLS = {('nv_recording', 'nv-bag-play'), ('nv_recording', 'nv-replay'),
         ('nv_bringup', 'nv-suite'), ('nv_bringup', 'nv-demo'), ('nv_bridge', 'nv-container')}
#: The hardware backend: it replaces the simulated one on a rig (the demo does not start it).
HARDWARE = {('nv_pulse_streamer', 'nv-pulse-streamer')}
#: Nodes a stack runs only when asked (the live view: --live, live:=true).
OPTIONAL = {('nv_recording', 'nv-live')}


def _console_scripts(package):
    """Return the executables declared in the package's setup.py (console_scripts)."""
    tree = ast.parse((ROOT / 'ros_ws' / 'src' / package / 'setup.py').read_text())
    scripts = []
    for node in ast.walk(tree):
        # The list of 'console_scripts' (not the nodes' 'nv_bridge.components' entries).
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    scripts += [item.value.split(' = ')[0] for item in value.elts
                                if re.fullmatch(r'[\w-]+ = [\w.]+:\w+', item.value)]
    return scripts


def test_readme_documents_every_executable():
    declared = sorted((p, exe) for p in NODE_PACKAGES for exe in _console_scripts(p))
    assert declared
    assert DOCUMENTED == declared


def test_readme_tells_how_to_build_with_colcon():
    assert 'source /opt/ros/jazzy/setup.bash' in README
    assert '\ncolcon build\n' in README
    assert 'ros2 launch nv_bringup nv_suite.launch.py' in README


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


def test_the_suite_description_starts_the_documented_nodes():
    # The launch file and the supervisor both start suite.SUITE (tests/ros/test_launch_parity.py
    # proves it); here: SUITE is what the README documents, less the tools.
    from nv_bringup import suite

    share = Path(get_package_share_directory('nv_bringup'))
    assert (share / 'launch' / 'nv_suite.launch.py').is_file()
    assert (share / 'config' / 'nv_suite.yaml').is_file()
    assert sorted((n.package, n.executable) for n in suite.SUITE) == sorted(
        set(DOCUMENTED) - TOOLS - HARDWARE - OPTIONAL)
    assert {(n.package, n.executable) for n in suite.stack(live=True)} - {
        (n.package, n.executable) for n in suite.SUITE} == OPTIONAL


@pytest.mark.parametrize('package, executable', DOCUMENTED)
def test_env_sh_puts_every_executable_on_path(package, executable):
    # A fresh bash with an empty PATH but for the system's: env.sh alone must find it.
    script = f'source scripts/env.sh && command -v {executable}'
    done = subprocess.run(['bash', '--noprofile', '--norc', '-c', script], cwd=ROOT,
                          capture_output=True, text=True, timeout=60,
                          env={'PATH': '/usr/bin:/bin', 'HOME': str(ROOT)})
    assert done.returncode == 0, done.stderr
    found = Path(done.stdout.strip())
    assert found == Path(get_package_prefix(package)) / 'lib' / package / executable


def test_executables_follow_one_style():
    # nv-<words>: the contracts nv-replay, nv-suite and nv-demo set the style for every other.
    assert DOCUMENTED
    assert [exe for _, exe in DOCUMENTED if not re.fullmatch(r'nv(-[a-z]+)+', exe)] == []
