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

"""Every Python file of the package carries the project's copyright header (nv_copyright)."""

from nv_copyright import ament_copyright_missing, check_package, run_ament_copyright
import pytest


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    check_package(__file__)


@pytest.mark.copyright
@pytest.mark.linter
@pytest.mark.skipif(ament_copyright_missing() is not None, reason=str(ament_copyright_missing()))
def test_ament_copyright():
    run_ament_copyright(__file__)
