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
What every ROS-free command of nv_core shares: argparse errors as exceptions, one-line errors.

A command (``python -m nv_core.simulation``, ``nv_core.inference``, ``nv_core.control``)
builds its parser from :class:`OneLineParser` (also as the ``parser_class`` of its
subcommands) and reports any :class:`~nv_core.errors.NVCoreError` with :func:`report_error`:
one line ``error: ...`` on stderr and exit code :data:`EXIT_BAD_INPUT`.
"""

import argparse
import sys

from nv_core.errors import NVCoreError, OptionError

#: Exit code of a command after a bad input (as argparse's for a bad option).
EXIT_BAD_INPUT = 2


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors raise :class:`~nv_core.errors.OptionError`."""

    def error(self, message: str) -> None:
        """Raise the error for the command's one-line report (not argparse's exit)."""
        raise OptionError(message)


def report_error(error: NVCoreError) -> int:
    """Print ``error`` as one line ``error: ...`` on stderr; return :data:`EXIT_BAD_INPUT`."""
    text = ' '.join(str(error).split())
    print(f'error: {text}', file=sys.stderr)
    return EXIT_BAD_INPUT
