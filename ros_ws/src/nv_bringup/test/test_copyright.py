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

The check is the project's own and always runs (ament_copyright is not published on PyPI); it
compares each file with the header written out below, so an altered header in any file,
this one included, fails it. Where ament_copyright is installed (a full ROS 2 installation)
it runs as well, as a second test.
"""

import importlib.util
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1]
HEADER = """\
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
# limitations under the License."""
EXCLUDED_PARTS = {'build', 'install', 'log', '__pycache__'}


def python_files(root):
    """Return the package's Python files, without build products."""
    files = []
    for path in sorted(Path(root).rglob('*.py')):
        parts = set(path.relative_to(root).parts)
        if not parts & EXCLUDED_PARTS and not any(p.endswith('.egg-info') for p in parts):
            files.append(path)
    return files


def files_without_header(root):
    """Return the paths (relative to root) of Python files that do not start with HEADER."""
    missing = []
    for path in python_files(root):
        text = path.read_text(encoding='utf-8')
        if text.startswith('#!'):
            text = text.split('\n', 1)[-1]
        if not text.startswith(HEADER + '\n'):
            missing.append(path.relative_to(root).as_posix())
    return missing


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    assert Path(__file__).resolve() in python_files(PACKAGE_DIR)
    missing = files_without_header(PACKAGE_DIR)
    assert not missing, 'Missing or altered copyright header in:\n' + '\n'.join(missing)


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright_check_finds_bad_headers(tmp_path):
    (tmp_path / 'good.py').write_text(HEADER + '\n\nX = 1\n', encoding='utf-8')
    (tmp_path / 'script.py').write_text('#!/usr/bin/env python3\n' + HEADER + '\n',
                                        encoding='utf-8')
    (tmp_path / 'none.py').write_text('X = 1\n', encoding='utf-8')
    (tmp_path / 'year.py').write_text(HEADER.replace('2026', '2025') + '\n', encoding='utf-8')
    (tmp_path / 'cut.py').write_text(HEADER.rsplit('\n', 1)[0] + '\n', encoding='utf-8')
    (tmp_path / 'build').mkdir()
    (tmp_path / 'build' / 'copy.py').write_text('X = 1\n', encoding='utf-8')
    assert files_without_header(tmp_path) == ['cut.py', 'none.py', 'year.py']


@pytest.mark.copyright
@pytest.mark.linter
@pytest.mark.skipif(importlib.util.find_spec('ament_copyright') is None,
                    reason='ament_copyright is not installed (not on PyPI); '
                           'test_copyright checks the header')
def test_ament_copyright():
    from ament_copyright.main import main
    rc = main(argv=[str(PACKAGE_DIR), str(PACKAGE_DIR / 'test')])
    assert rc == 0, 'Found errors'
