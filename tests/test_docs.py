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
The README stays short and the docs stay navigable.

- README.md has at most 250 lines.
- No line of README.md or docs/*.md is longer than 99 characters, except where it cannot be
  wrapped: a Markdown table row (a line whose first non-blank character is ``|``), a line of a
  fenced block whose info string is ``text`` (program output, kept as printed), and a line
  that fits once its URLs (``scheme://...``) are removed. Prose, headings, lists and
  ``bash``/``python`` blocks are not exempt: they wrap (a shell line with a backslash).
- Every docs/*.md page is linked from the README.
- Every relative link of README.md and docs/*.md (outside code) points to an existing file,
  and a ``#fragment`` into a Markdown file names one of its headings (GitHub's anchors).
"""

from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / 'README.md'
DOCS = sorted((ROOT / 'docs').glob('*.md'))
PAGES = [README] + DOCS
MAX_README_LINES = 250
MAX_COLUMNS = 99
_FENCE = re.compile(r'^\s*(```|~~~)')
_URL = re.compile(r'[a-z][a-z0-9+.-]*://\S+')
_LINK = re.compile(r'!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+"[^"]*")?\s*\)')
_CODE_SPAN = re.compile(r'(`+).+?\1')


def _ids(pages):
    return [str(p.relative_to(ROOT)) for p in pages]


def prose_lines(text):
    """
    Yield ``(line number, line, fence info)`` of a Markdown text.

    ``fence info`` is None outside a fenced code block, the block's info string inside it
    (``''`` for a bare fence); the fence lines themselves are not yielded.
    """
    info = None
    for number, line in enumerate(text.splitlines(), 1):
        match = _FENCE.match(line)
        if match:
            info = line.strip()[3:].strip() if info is None else None
            continue
        yield number, line, info


def too_long(text):
    """Return the numbers of the lines that break the column rule (see the module docstring)."""
    bad = []
    for number, line, info in prose_lines(text):
        if len(line) <= MAX_COLUMNS:
            continue
        if info is None and line.lstrip().startswith('|'):
            continue                                    # a table row
        if info == 'text':
            continue                                    # program output, as printed
        if len(_URL.sub('', line)) <= MAX_COLUMNS:
            continue                                    # only a URL makes it long
        bad.append(number)
    return bad


def links(text):
    """Return the link targets of a Markdown text, outside code blocks and code spans."""
    found = []
    for _, line, info in prose_lines(text):
        if info is None:
            found.extend(_LINK.findall(_CODE_SPAN.sub('', line)))
    return found


def anchors(text):
    """Return the GitHub anchors of the headings of a Markdown text."""
    seen = {}
    result = set()
    for _, line, info in prose_lines(text):
        if info is not None or not re.match(r'^#{1,6}\s', line):
            continue
        title = line.lstrip('#').strip().lower()
        slug = re.sub(r'[^\w\- ]', '', title).replace(' ', '-')
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        result.add(slug if count == 0 else f'{slug}-{count}')
    return result


def broken_links(page):
    """Return the relative links of ``page`` whose file (or heading) does not exist."""
    broken = []
    for target in links(page.read_text(encoding='utf-8')):
        if re.match(r'^[a-z][a-z0-9+.-]*:', target) or target.startswith('#'):
            continue                                    # a URL, mailto:, or an in-page anchor
        path, _, fragment = target.partition('#')
        resolved = (page.parent / path).resolve()
        if not resolved.is_file():
            broken.append(target)
        elif fragment and resolved.suffix == '.md' and \
                fragment not in anchors(resolved.read_text(encoding='utf-8')):
            broken.append(target)
    return broken


def test_the_readme_is_short():
    lines = README.read_text(encoding='utf-8').splitlines()
    assert len(lines) <= MAX_README_LINES


@pytest.mark.parametrize('page', PAGES, ids=_ids(PAGES))
def test_no_line_is_longer_than_99_columns(page):
    assert too_long(page.read_text(encoding='utf-8')) == []


def test_every_docs_page_is_linked_from_the_readme():
    linked = {(ROOT / target.partition('#')[0]).resolve()
              for target in links(README.read_text(encoding='utf-8'))}
    assert DOCS
    assert [p.name for p in DOCS if p.resolve() not in linked] == []


@pytest.mark.parametrize('page', PAGES, ids=_ids(PAGES))
def test_every_relative_link_resolves(page):
    assert broken_links(page) == []


class TestTheRulesCatchWhatTheyShould:
    """The helpers above on small texts: each rule fails where it should."""

    def test_a_long_prose_line_is_too_long(self):
        assert too_long('short\n' + 'word ' * 20 + 'x' * 10 + '\n') == [2]

    def test_a_long_shell_line_is_too_long(self):
        assert too_long('```bash\n' + 'x ' * 50 + '\n```\n') == [2]

    def test_table_rows_output_and_urls_may_be_long(self):
        text = ('| ' + 'cell | ' * 30 + '\n\n```text\n' + 'o' * 120 + '\n```\n'
                + 'see https://example.org/' + 'p' * 100 + '\n')
        assert too_long(text) == []

    def test_a_table_row_inside_a_shell_block_is_not_exempt(self):
        assert too_long('```bash\n| ' + 'x ' * 60 + '\n```\n') == [2]

    def test_links_outside_code_only(self):
        text = ('[a](docs/a.md) `[b](b.md)` ![c](c.png)\n```\n[d](d.md)\n```\n'
                '[e](https://example.org) [f](f.md#part)\n')
        assert links(text) == ['docs/a.md', 'c.png', 'https://example.org', 'f.md#part']

    def test_anchors_follow_github(self):
        text = ('# The demo (`make demo`)\n## Timings of the two commands\n'
                '## Timings of the two commands\n')
        assert anchors(text) == {'the-demo-make-demo', 'timings-of-the-two-commands',
                                 'timings-of-the-two-commands-1'}

    def test_a_missing_file_or_heading_is_broken(self, tmp_path):
        (tmp_path / 'b.md').write_text('# Here\n', encoding='utf-8')
        page = tmp_path / 'a.md'
        page.write_text('[ok](b.md#here) [no](c.md) [bad](b.md#there) [in](#x)\n',
                        encoding='utf-8')
        assert broken_links(page) == ['c.md', 'b.md#there']
