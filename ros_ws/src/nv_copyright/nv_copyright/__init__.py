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
The project's copyright check: every Python file of a package starts with the Apache-2.0 header.

ament_copyright is not published on PyPI, so the packages' ``test/test_copyright.py`` call this
check, which always runs: it compares each file with :data:`HEADER` written out below, so an
altered header in any file fails it. Where ament_copyright is installed (a full ROS 2
installation) the packages run it as well, as a second test (:func:`run_ament_copyright`).
"""

import importlib.util
from pathlib import Path
from typing import List, Optional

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
#: Directories that hold build products, never checked.
EXCLUDED_PARTS = {'build', 'install', 'log', '__pycache__'}


def python_files(root: Path) -> List[Path]:
    """Return the Python files below ``root``, without build products, sorted."""
    files = []
    for path in sorted(Path(root).rglob('*.py')):
        parts = set(path.relative_to(root).parts)
        if not parts & EXCLUDED_PARTS and not any(p.endswith('.egg-info') for p in parts):
            files.append(path)
    return files


def files_without_header(root: Path) -> List[str]:
    """Return the paths (relative to ``root``) of Python files that do not start with HEADER."""
    missing = []
    for path in python_files(root):
        text = path.read_text(encoding='utf-8')
        if text.startswith('#!'):
            text = text.split('\n', 1)[-1]
        if not text.startswith(HEADER + '\n'):
            missing.append(path.relative_to(root).as_posix())
    return missing


def check_package(test_file: str) -> None:
    """
    Assert that every Python file of the package of ``test_file`` carries the header.

    ``test_file`` is the calling test's ``__file__`` (in ``<package>/test/``); the package
    directory is its parent's parent, and the test file itself must be among the files checked.
    """
    package_dir = Path(test_file).resolve().parents[1]
    assert Path(test_file).resolve() in python_files(package_dir), \
        f'{test_file} is not below its package {package_dir}'
    missing = files_without_header(package_dir)
    assert not missing, 'Missing or altered copyright header in:\n' + '\n'.join(missing)


def ament_copyright_missing() -> Optional[str]:
    """Return why ament_copyright cannot run here, or None when it is installed."""
    if importlib.util.find_spec('ament_copyright') is None:
        return ('ament_copyright is not installed (not on PyPI); test_copyright checks the '
                'header')
    return None


def run_ament_copyright(test_file: str) -> None:
    """Assert that ament_copyright finds no error in the package of ``test_file``."""
    from ament_copyright.main import main

    package_dir = Path(test_file).resolve().parents[1]
    rc = main(argv=[str(package_dir), str(package_dir / 'test')])
    assert rc == 0, 'Found errors'
