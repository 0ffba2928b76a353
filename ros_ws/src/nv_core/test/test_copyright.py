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
Every Python file of the package carries the project's Apache-2.0 copyright header.

The check is the project's own, because ament_copyright is not published on PyPI; on a full
ROS 2 installation ament_copyright runs as well.
"""

from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1]
HEADER = Path(__file__).read_text(encoding='utf-8').split('\n\n', 1)[0]
EXCLUDED_PARTS = {'build', 'install', 'log', '__pycache__'}


def _python_files():
    for path in sorted(PACKAGE_DIR.rglob('*.py')):
        parts = set(path.relative_to(PACKAGE_DIR).parts)
        if not parts & EXCLUDED_PARTS and not any(p.endswith('.egg-info') for p in parts):
            yield path


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    missing = []
    for path in _python_files():
        text = path.read_text(encoding='utf-8')
        if text.startswith('#!'):
            text = text.split('\n', 1)[1]
        if not text.startswith(HEADER):
            missing.append(str(path))
    assert HEADER.startswith('# Copyright 2026 The NV Thermometry Suite Authors')
    assert not missing, 'Missing or altered copyright header in:\n' + '\n'.join(missing)


@pytest.mark.copyright
@pytest.mark.linter
def test_ament_copyright():
    ament_copyright = pytest.importorskip('ament_copyright.main')
    rc = ament_copyright.main(argv=[str(PACKAGE_DIR), str(PACKAGE_DIR / 'test')])
    assert rc == 0, 'Found errors'
