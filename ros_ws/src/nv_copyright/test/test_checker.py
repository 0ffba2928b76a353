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

"""The copyright check itself, on synthetic files: it finds every kind of bad header."""

from nv_copyright import check_package, files_without_header, HEADER
import pytest


@pytest.mark.copyright
@pytest.mark.linter
def test_finds_bad_headers(tmp_path):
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
def test_check_package_fails_on_a_package_with_a_bad_file(tmp_path):
    (tmp_path / 'test').mkdir()
    test_file = tmp_path / 'test' / 'test_copyright.py'
    test_file.write_text(HEADER + '\n', encoding='utf-8')
    check_package(str(test_file))
    (tmp_path / 'bad.py').write_text('X = 1\n', encoding='utf-8')
    with pytest.raises(AssertionError, match='bad.py'):
        check_package(str(test_file))


@pytest.mark.copyright
@pytest.mark.linter
def test_check_package_fails_when_the_test_file_is_not_checked(tmp_path):
    with pytest.raises(AssertionError, match='not below its package'):
        check_package(str(tmp_path / 'elsewhere.py'))
