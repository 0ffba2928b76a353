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
Checks that can fail: the lint tests are strict and alike, and no test skips what is required.

* Every Python package of ros_ws/src has the three lint tests; none of them carries an xfail or
  an environment switch; the copyright test is one file, the same in every package.
* No test skips itself on a missing module of the suite (``importorskip('nv_core...')``) or
  of a required test dependency (requirements/dev.txt): a missing one must fail the run.
* The required test dependencies are installed and listed in requirements/dev.txt.
"""

import ast
import importlib
from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'ros_ws' / 'src'
PYTHON_PACKAGES = sorted(p.parent.name for p in SRC.glob('*/setup.py'))
LINT_TESTS = ('test_copyright.py', 'test_flake8.py', 'test_pep257.py')
SUITE_MODULES = ('nv_core', 'nv_msgs_py', 'nv_bridge', 'nv_sim_backend', 'nv_sequencer',
                 'nv_estimator', 'nv_recording', 'nv_pulse_streamer', 'nv_bringup')
#: Required test dependencies: import name -> distribution name in requirements/dev.txt.
REQUIRED = {'qutip': 'qutip', 'pytest_timeout': 'pytest-timeout', 'xdist': 'pytest-xdist',
            'tqdm': 'tqdm', 'numpy': 'numpy', 'scipy': 'scipy'}


def suite_test_files():
    """Return the test files of the suite: tests/ and every package's test/."""
    files = sorted((ROOT / 'tests').rglob('*.py'))
    files += sorted(path for package in SRC.iterdir() for path in package.glob('test/*.py'))
    return files


def importorskip_targets(path):
    """Return the module names given to importorskip calls in a file."""
    tree = ast.parse(path.read_text(encoding='utf-8'), filename=str(path))
    names = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or not node.args:
            continue
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', None)
        arg = node.args[0]
        if name == 'importorskip' and isinstance(arg, ast.Constant):
            names.append(str(arg.value))
    return names


def test_python_packages_found():
    assert {'nv_core', 'nv_estimator', 'nv_sequencer', 'nv_sim_backend', 'nv_recording',
            'nv_bringup'} <= set(PYTHON_PACKAGES)


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_package_has_strict_lint_tests(package):
    for name in LINT_TESTS:
        text = (SRC / package / 'test' / name).read_text(encoding='utf-8')
        for word in ('xfail', 'NV_STRICT', 'os.environ'):
            assert word not in text, f'{package}/test/{name}: {word}'


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_copyright_test_is_the_same_everywhere(package):
    reference = (SRC / 'nv_core' / 'test' / 'test_copyright.py').read_bytes()
    assert (SRC / package / 'test' / 'test_copyright.py').read_bytes() == reference, (
        f'copy ros_ws/src/nv_core/test/test_copyright.py to {package}/test/')


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_copyright_test_calls_the_one_check(package):
    # One implementation (nv_copyright); each package's file only calls it.
    text = (SRC / package / 'test' / 'test_copyright.py').read_text(encoding='utf-8')
    assert 'check_package(__file__)' in text
    assert 'HEADER =' not in text and 'def files_without_header' not in text
    if package != 'nv_copyright':
        xml = (SRC / package / 'package.xml').read_text(encoding='utf-8')
        assert '<test_depend>nv_copyright</test_depend>' in xml


def test_importorskip_finder_sees_calls(tmp_path):
    sample = tmp_path / 'sample.py'
    sample.write_text("import pytest\nq = pytest.importorskip('qutip')\n"
                      "from pytest import importorskip\nimportorskip('nv_core.analysis')\n",
                      encoding='utf-8')
    assert importorskip_targets(sample) == ['qutip', 'nv_core.analysis']


def test_no_importorskip_of_required_modules():
    required = SUITE_MODULES + tuple(REQUIRED)
    found = []
    for path in suite_test_files():
        for target in importorskip_targets(path):
            if target.split('.')[0] in required:
                found.append(f'{path.relative_to(ROOT)}: importorskip({target!r})')
    assert not found, 'a missing required module must fail, not skip:\n' + '\n'.join(found)


@pytest.mark.parametrize('module', sorted(REQUIRED))
def test_required_test_dependency_is_installed(module):
    importlib.import_module(module)


def test_required_test_dependencies_are_in_dev_requirements():
    text = (ROOT / 'requirements' / 'dev.txt').read_text(encoding='utf-8')
    listed = {re.split(r'[<>=\[; ]', line.strip(), maxsplit=1)[0].lower()
              for line in text.splitlines() if line.strip() and not line.startswith('#')}
    assert set(REQUIRED.values()) <= listed
