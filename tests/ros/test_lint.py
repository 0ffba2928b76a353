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
Lint of the project's own files outside the packages.

tests/, bench/ and scripts/ meet the same rules as the packages: the ROS 2 flake8 and pep257
settings and the copyright header (also in the shell scripts and the Makefile).
"""

from pathlib import Path

from ament_flake8.main import main_with_errors
from ament_pep257.main import main as pep257_main
import pytest

ROOT = Path(__file__).resolve().parents[2]
PATHS = [ROOT / 'tests', ROOT / 'bench', ROOT / 'scripts']
HEADER = Path(__file__).read_text(encoding='utf-8').split('\n\n', 1)[0]


def python_files(root=ROOT, paths=PATHS):
    """Return the project's Python files under ``paths``, not in hidden folders (venvs)."""
    return [f for p in paths for f in sorted(p.rglob('*.py'))
            if not any(part.startswith('.') for part in f.relative_to(root).parts)]


def test_hidden_folders_are_not_linted(tmp_path):
    # A benchmark venv (bench/.venv-qinfer) holds third-party code: not ours to lint.
    hidden = tmp_path / 'bench' / '.venv-x' / 'lib'
    hidden.mkdir(parents=True)
    (hidden / 'third_party.py').write_text('x=1\n')
    (tmp_path / 'bench' / 'ours.py').write_text('x = 1\n')
    assert python_files(tmp_path, [tmp_path / 'bench']) == [tmp_path / 'bench' / 'ours.py']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=[str(p) for p in python_files()])
    assert rc == 0, '\n'.join(errors)


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    assert pep257_main(argv=[str(p) for p in python_files()]) == 0


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    files = python_files()
    files += sorted((ROOT / 'scripts').glob('*.sh')) + [ROOT / 'Makefile', ROOT / '.ci' / 'run']
    missing = []
    for path in files:
        lines = path.read_text(encoding='utf-8').splitlines()
        while lines and (lines[0].startswith('#!') or lines[0].startswith('# shellcheck')):
            lines.pop(0)
        if not '\n'.join(lines).startswith(HEADER):
            missing.append(str(path.relative_to(ROOT)))
    assert not missing
