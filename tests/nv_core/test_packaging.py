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
nv_core stands alone: pip-installable, ships its angle table, never imports rclpy.

The package is built and installed from a copy in a temporary directory: a pip build in the
source tree (setuptools' in-tree ``build/`` and ``nv_core.egg-info/``) would write into it.
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[2] / 'ros_ws' / 'src' / 'nv_core'
#: Build products and caches that are never copied (nor part of a source tree).
BUILD_PRODUCTS = ('build', 'dist', 'install', 'log', '*.egg-info', '__pycache__', '*.pyc')


def source_modules():
    """Return the dotted names of every module of the nv_core source (no __main__)."""
    root = PACKAGE_DIR / 'nv_core'
    names = []
    for path in sorted(root.rglob('*.py')):
        parts = path.relative_to(PACKAGE_DIR).with_suffix('').parts
        if '__pycache__' in parts or parts[-1] == '__main__':
            continue
        names.append('.'.join(parts[:-1] if parts[-1] == '__init__' else parts))
    return names


def tree_state(root):
    """Return {relative path: (size, mtime_ns)} of every file below root, without caches."""
    state = {}
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d != '__pycache__']
        for name in filenames:
            if name.endswith('.pyc'):
                continue
            path = Path(dirpath) / name
            stat = path.stat()
            state[path.relative_to(root).as_posix()] = (stat.st_size, stat.st_mtime_ns)
    return state


@pytest.fixture(scope='module')
def installed(tmp_path_factory):
    """``pip install --no-deps`` of a copy of the package into an empty target directory."""
    before = tree_state(PACKAGE_DIR)
    source = tmp_path_factory.mktemp('source') / 'nv_core'
    shutil.copytree(PACKAGE_DIR, source, ignore=shutil.ignore_patterns(*BUILD_PRODUCTS))
    target = tmp_path_factory.mktemp('site')
    build = tmp_path_factory.mktemp('build')
    env = dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK='1', TMPDIR=str(build))
    proc = subprocess.run(
        [sys.executable, '-m', 'pip', 'install', '--no-deps', '--no-build-isolation',
         '--quiet', '--target', str(target), str(source)],
        capture_output=True, text=True, env=env, timeout=300, cwd=str(build))
    assert proc.returncode == 0, proc.stderr
    return {'target': target, 'source': source, 'before': before}


def _run(code, site):
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    env['PYTHONPATH'] = str(site)
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          env=env, timeout=120, cwd=str(site))


def test_install_does_not_write_into_the_source_tree(installed):
    # The build happened in the copy (setuptools' in-tree build directory is there) ...
    assert (installed['source'] / 'build').is_dir()
    # ... and left the package's source tree exactly as it was.
    assert tree_state(PACKAGE_DIR) == installed['before']


def test_installed_package_imports_every_module_without_ros(installed):
    site = installed['target']
    modules = source_modules()
    assert {'nv_core.photons', 'nv_core.information', 'nv_core.parameters'} <= set(modules)
    code = ('import sys\n'
            f'import importlib\nfor m in {modules!r}:\n'
            '    importlib.import_module(m)\n'
            'import nv_core\nprint(nv_core.__file__)\n'
            "print(sorted(k for k in sys.modules if k.split('.')[0] in "
            "('rclpy', 'rosidl_runtime_py', 'nv_msgs_py')))\n")
    proc = _run(code, site)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith(str(site))
    assert lines[1] == '[]'


def test_installed_package_ships_the_angle_table(installed):
    code = ('from nv_core.angle_table import load_default_angle_table\n'
            't = load_default_angle_table()\n'
            'e = t.lookup(10, 3.0)\n'
            'print(len(t.entries), e.depth, round(e.chi_per_k, 2))\n')
    proc = _run(code, installed['target'])
    assert proc.returncode == 0, proc.stderr
    count, depth, chi = proc.stdout.split()
    assert int(count) >= 8 and int(depth) == 10
    assert abs(float(chi) - 12.87) < 0.01


def test_source_never_imports_rclpy():
    for path in (PACKAGE_DIR / 'nv_core').rglob('*.py'):
        text = path.read_text(encoding='utf-8')
        assert 'import rclpy' not in text and 'from rclpy' not in text, path


def test_source_tree_check_sees_new_files(list_tree_files, tmp_path):
    # The check of tests/nv_core/conftest.py: new files count, bytecode caches do not.
    (tmp_path / 'pkg').mkdir()
    (tmp_path / 'pkg' / 'module.py').write_text('X = 1\n', encoding='utf-8')
    before = list_tree_files(tmp_path)
    (tmp_path / 'pkg' / '__pycache__').mkdir()
    (tmp_path / 'pkg' / '__pycache__' / 'module.cpython-311.pyc').write_bytes(b'')
    assert list_tree_files(tmp_path) == before == {'pkg/module.py'}
    (tmp_path / 'pkg' / 'build' / 'lib').mkdir(parents=True)
    (tmp_path / 'pkg' / 'build' / 'lib' / 'module.py').write_text('X = 1\n', encoding='utf-8')
    (tmp_path / 'pkg.egg-info').mkdir()
    (tmp_path / 'pkg.egg-info' / 'PKG-INFO').write_text('', encoding='utf-8')
    assert list_tree_files(tmp_path) - before == {'pkg/build/lib/module.py',
                                                  'pkg.egg-info/PKG-INFO'}
