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


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=[str(p) for p in PATHS])
    assert rc == 0, '\n'.join(errors)


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    assert pep257_main(argv=[str(p) for p in PATHS]) == 0


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    files = [f for p in PATHS for f in ([p] if p.is_file() else sorted(p.rglob('*.py')))]
    files += sorted((ROOT / 'scripts').glob('*.sh')) + [ROOT / 'Makefile', ROOT / '.ci' / 'run']
    missing = []
    for path in files:
        lines = path.read_text(encoding='utf-8').splitlines()
        while lines and (lines[0].startswith('#!') or lines[0].startswith('# shellcheck')):
            lines.pop(0)
        if not '\n'.join(lines).startswith(HEADER):
            missing.append(str(path.relative_to(ROOT)))
    assert not missing
