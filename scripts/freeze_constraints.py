#!/usr/bin/env python3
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
Print a pip constraints file pinning every distribution installed in this Python.

Unlike ``pip freeze``, it leaves out pip itself and the metadata directories that some ROS wheels
carry inside them (e.g. a second ``rclpy`` next to ``ros-rclpy``): those were not installed by
pip (no INSTALLER file) and do not exist on PyPI. It records the Python version the pins were
resolved with as a line ``# python X.Y``, which ``scripts/check_prereqs.sh`` requires of the
interpreter that creates the virtual environment. Used by ``make constraints``.
"""

import importlib.metadata
import sys


HEADER = """\
# Every version of the development environment, pinned (pip constraints file).
# Used as: pip install -r requirements/dev.txt -c requirements/constraints.txt
# Regenerate after changing dev.txt: make constraints (then review the diff).
# The Python version the pins were resolved with (scripts/check_prereqs.sh requires it):"""


def python_line() -> str:
    """Return the line that records this interpreter's version, '# python X.Y'."""
    return '# python %d.%d' % sys.version_info[:2]


def main() -> None:
    pins = {}
    for dist in importlib.metadata.distributions():
        name = dist.metadata['Name']
        if dist.read_text('INSTALLER') is None or name.lower() == 'pip':
            continue
        pins[name.lower()] = f'{name}=={dist.version}'
    print(HEADER)
    print(python_line())
    for key in sorted(pins):
        print(pins[key])


if __name__ == '__main__':
    main()
