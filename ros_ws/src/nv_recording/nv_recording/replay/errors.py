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

"""The error of a bad input of ``nv-replay`` and its one-line text."""

#: Name of the console script.
PROGRAM = 'nv-replay'


class ReplayError(Exception):
    """A bad input of the command: printed as one line ``error: ...``, exit code 2."""


def one_line(error: BaseException) -> str:
    """Return ``Type: text`` of ``error`` on one line (``Type`` alone if it has no text)."""
    text = ' '.join(str(error).split())
    return f'{type(error).__name__}: {text}' if text else type(error).__name__
