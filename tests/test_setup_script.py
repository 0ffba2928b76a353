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
The set-up says what it needs: scripts/check_prereqs.sh, also run by scripts/setup_venv.sh.

Each case runs the check with a PATH from which some tools were removed (a directory of links to
every other executable of the test's PATH) or with a fake Python reporting another version,
and expects exit code 1 and one line on stderr naming what is missing. No venv is created:
``setup_venv.sh --check-only`` stops after the check.
"""

import os
from pathlib import Path
import re
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHECK = ROOT / 'scripts' / 'check_prereqs.sh'
SETUP = ROOT / 'scripts' / 'setup_venv.sh'
CONSTRAINTS = ROOT / 'requirements' / 'constraints.txt'
BASH = '/bin/bash'
COMPILERS_C = ('cc', 'gcc', 'clang')
COMPILERS_CXX = ('c++', 'g++', 'clang++')


def recorded_python():
    """Return the 'X.Y' of the '# python X.Y' line of requirements/constraints.txt."""
    for line in CONSTRAINTS.read_text(encoding='utf-8').splitlines():
        match = re.fullmatch(r'# python (\d+\.\d+)', line)
        if match:
            return match.group(1)
    raise AssertionError('requirements/constraints.txt records no "# python X.Y" line')


def path_without(tmp_path, removed):
    """Return a PATH of one directory linking every executable of PATH but ``removed``."""
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    for directory in os.environ['PATH'].split(os.pathsep):
        if not os.path.isdir(directory):
            continue
        for name in os.listdir(directory):
            source = os.path.join(directory, name)
            link = bin_dir / name
            if name in removed or link.exists() or not os.access(source, os.X_OK) \
                    or os.path.isdir(source):
                continue
            link.symlink_to(source)
    return str(bin_dir)


def run(script, path, python=sys.executable, args=(), **extra):
    env = {'PATH': path, 'HOME': os.environ.get('HOME', '/tmp'), 'PYTHON': str(python)}
    env.update(extra)
    return subprocess.run([BASH, str(script), *args], capture_output=True, text=True,
                          env=env, timeout=60, cwd=str(ROOT))


def assert_one_line_naming(proc, *words):
    assert proc.returncode == 1, proc.stdout + proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith('setup: missing ')
    for word in words:
        assert word in lines[0]
    assert proc.stdout == ''


def fake_python(tmp_path, version):
    fake = tmp_path / 'python-fake'
    fake.write_text(f'#!/bin/sh\necho {version}\n', encoding='utf-8')
    fake.chmod(0o755)
    return fake


def test_constraints_record_the_python_of_this_environment():
    assert recorded_python() == '%d.%d' % sys.version_info[:2]


def test_freeze_constraints_records_the_python_version():
    proc = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'freeze_constraints.py')],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert '# python %d.%d' % sys.version_info[:2] in proc.stdout.splitlines()[:6]


def test_everything_present_passes():
    proc = run(CHECK, os.environ['PATH'])
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, '', '')


def test_setup_check_only_passes_without_installing():
    proc = run(SETUP, os.environ['PATH'], args=['--check-only'])
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, '', '')


def test_missing_cmake(tmp_path):
    assert_one_line_naming(run(CHECK, path_without(tmp_path, {'cmake'})), 'cmake')


def test_setup_stops_on_missing_cmake(tmp_path):
    # setup_venv.sh runs the check first and stops there (no venv is touched).
    proc = run(SETUP, path_without(tmp_path, {'cmake'}), args=['--check-only'])
    assert_one_line_naming(proc, 'cmake')


@pytest.mark.parametrize('removed, words', [
    pytest.param(COMPILERS_C, ['C compiler'], id='c'),
    pytest.param(COMPILERS_CXX, ['C++ compiler'], id='c++'),
    pytest.param(COMPILERS_C + COMPILERS_CXX + ('cmake',),
                 ['cmake', 'a C compiler', 'a C++ compiler'], id='all-three'),
])
def test_missing_compilers(tmp_path, removed, words):
    assert_one_line_naming(run(CHECK, path_without(tmp_path, set(removed))), *words)


def test_cc_that_does_not_exist(tmp_path):
    proc = run(CHECK, os.environ['PATH'], CC='no-such-cc')
    assert_one_line_naming(proc, '$CC=no-such-cc')


def test_other_python_version(tmp_path):
    proc = run(CHECK, os.environ['PATH'], python=fake_python(tmp_path, '3.9'))
    assert_one_line_naming(proc, f'Python {recorded_python()}', 'is Python 3.9')


def test_python_not_found(tmp_path):
    proc = run(CHECK, os.environ['PATH'], python='no-such-python3')
    assert_one_line_naming(proc, 'no-such-python3 not found')


def test_setup_stops_on_other_python_when_creating_the_venv(tmp_path):
    # Without a working .venv the check applies to $PYTHON: run a copy of the scripts in an
    # empty tree, so that the real .venv is neither seen nor touched.
    (tmp_path / 'scripts').mkdir()
    (tmp_path / 'requirements').mkdir()
    for name in ('check_prereqs.sh', 'setup_venv.sh'):
        (tmp_path / 'scripts' / name).write_bytes((ROOT / 'scripts' / name).read_bytes())
    (tmp_path / 'requirements' / 'constraints.txt').write_bytes(CONSTRAINTS.read_bytes())
    proc = run(tmp_path / 'scripts' / 'setup_venv.sh', os.environ['PATH'],
               python=fake_python(tmp_path, '3.13'))
    assert_one_line_naming(proc, f'Python {recorded_python()}', 'is Python 3.13')
    assert not (tmp_path / '.venv').exists()


def test_constraints_without_python_line(tmp_path):
    (tmp_path / 'scripts').mkdir()
    (tmp_path / 'requirements').mkdir()
    (tmp_path / 'scripts' / 'check_prereqs.sh').write_bytes(CHECK.read_bytes())
    (tmp_path / 'requirements' / 'constraints.txt').write_text('numpy==2.0\n', encoding='utf-8')
    proc = run(tmp_path / 'scripts' / 'check_prereqs.sh', os.environ['PATH'])
    assert_one_line_naming(proc, "'# python X.Y'")
