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

"""nv_core stands alone: pip-installable, ships its angle table, never imports rclpy."""

import os
from pathlib import Path
import subprocess
import sys

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[2] / 'ros_ws' / 'src' / 'nv_core'
MODULES = ('analysis', 'control', 'decoherence', 'errors', 'information', 'paper',
           'parameters', 'photons', 'programs', 'response', 'transduction')


@pytest.fixture(scope='module')
def installed(tmp_path_factory):
    """``pip install --no-deps`` of the package into an empty target directory."""
    target = tmp_path_factory.mktemp('site')
    build = tmp_path_factory.mktemp('build')
    env = dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK='1', TMPDIR=str(build))
    proc = subprocess.run(
        [sys.executable, '-m', 'pip', 'install', '--no-deps', '--no-build-isolation',
         '--quiet', '--target', str(target), str(PACKAGE_DIR)],
        capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return target


def _run(code, site):
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    env['PYTHONPATH'] = str(site)
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          env=env, timeout=120, cwd=str(site))


def test_installed_package_imports_every_module_without_ros(installed):
    code = ('import sys\n'
            f'import importlib\nfor m in {MODULES!r}:\n'
            "    importlib.import_module('nv_core.' + m)\n"
            'import nv_core\nprint(nv_core.__file__)\n'
            "print(sorted(k for k in sys.modules if k.split('.')[0] in "
            "('rclpy', 'rosidl_runtime_py', 'nv_msgs_py')))\n")
    proc = _run(code, installed)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith(str(installed))
    assert lines[1] == '[]'


def test_installed_package_ships_the_angle_table(installed):
    code = ('from nv_core.control import load_default_angle_table\n'
            't = load_default_angle_table()\n'
            'e = t.lookup(10, 3.0)\n'
            'print(len(t.entries), e.depth, round(e.chi_per_k, 2))\n')
    proc = _run(code, installed)
    assert proc.returncode == 0, proc.stderr
    count, depth, chi = proc.stdout.split()
    assert int(count) >= 8 and int(depth) == 10
    assert abs(float(chi) - 12.87) < 0.01


def test_source_never_imports_rclpy():
    for path in (PACKAGE_DIR / 'nv_core').rglob('*.py'):
        text = path.read_text(encoding='utf-8')
        assert 'import rclpy' not in text and 'from rclpy' not in text, path
