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
The Foxglove layout shipped with nv_recording names only topics and fields that exist.

Every topic of the layout must be in the Topics table of docs/topics.md (which gives its
type), and every message path (``/topic.field.subfield``) must resolve through the ``.msg``
files: the suite's own from the source tree, the standard ones from the installed packages.
Plotted fields must be numbers; the layout's panel tree must use every configured panel once.
"""

import json
from pathlib import Path
import re

from ament_index_python.packages import get_package_share_directory
import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYOUT = ROOT / 'ros_ws' / 'src' / 'nv_recording' / 'foxglove' / 'nv_thermometry.json'
SUITE_MSG_DIR = ROOT / 'ros_ws' / 'src' / 'nv_msgs_py' / 'msg'
NUMERIC = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
           'int32', 'uint32', 'int64', 'uint64'}
PRIMITIVE = NUMERIC | {'string', 'wstring'}
BUILTIN = {'builtin_interfaces/Time': {'sec': 'int32', 'nanosec': 'uint32'},
           'builtin_interfaces/Duration': {'sec': 'int32', 'nanosec': 'uint32'}}
_ROW = re.compile(r'^\|\s*`(/[^`]+)`\s*\|\s*`([a-z_]+)/msg/([A-Za-z0-9]+)`')


def readme_topics():
    """Return ``{topic: 'pkg/Type'}`` from the Topics table of docs/topics.md."""
    topics = {}
    for line in (ROOT / 'docs' / 'topics.md').read_text(encoding='utf-8').splitlines():
        match = _ROW.match(line)
        if match:
            topics[match.group(1)] = f'{match.group(2)}/{match.group(3)}'
    return topics


def msg_fields(type_name):
    """Return ``{field: type}`` of ``pkg/Type`` (arrays keep their ``[]``) from its .msg."""
    if type_name in BUILTIN:
        return BUILTIN[type_name]
    package, name = type_name.split('/')
    if package == 'nv_msgs_py':
        path = SUITE_MSG_DIR / f'{name}.msg'
    else:
        path = Path(get_package_share_directory(package)) / 'msg' / f'{name}.msg'
    fields = {}
    for line in path.read_text(encoding='utf-8').splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type, rest = line.split(None, 1)
        field_name = rest.split()[0]
        if '=' in field_name:
            continue                                # a constant
        base = re.sub(r'\[.*\]$', '', field_type)
        array = field_type != base
        if base not in PRIMITIVE and '/' not in base:
            base = f'{package}/{base}'
        if base == 'Header':
            base = 'std_msgs/Header'
        fields[field_name] = base + ('[]' if array else '')
    return fields


def resolve(path, topics):
    """Return the type of message path ``/topic.a.b`` (the topic's type for a bare topic)."""
    names = sorted((t for t in topics if path == t or path.startswith(t + '.')), key=len)
    assert names, f'{path}: topic not in the Topics table of docs/topics.md'
    topic = names[-1]
    current = topics[topic]
    for field in filter(None, path[len(topic):].split('.')):
        assert not current.endswith('[]') and current not in PRIMITIVE, \
            f'{path}: {field!r} is not a field of {current}'
        fields = msg_fields(current)
        assert field in fields, f'{path}: {current} has no field {field!r} ({sorted(fields)})'
        current = fields[field]
    return current


def layout_paths(layout):
    """Yield ``(panel id, path, needs a number)`` of every message path of the layout."""
    for panel, config in layout['configById'].items():
        kind = panel.split('!')[0]
        for entry in config.get('paths', []):
            yield panel, entry['value'], kind == 'Plot'
        for key in ('topicPath', 'topicToRender'):
            if config.get(key):
                yield panel, config[key], False


def layout_leaves(node):
    """Return the panel ids of a layout tree (a panel id or a split)."""
    if isinstance(node, str):
        return [node]
    return layout_leaves(node['first']) + layout_leaves(node['second'])


@pytest.fixture(scope='module')
def layout():
    return json.loads(LAYOUT.read_text(encoding='utf-8'))


def test_the_readme_table_gives_the_topics_of_the_suite():
    topics = readme_topics()
    assert topics['/nv/counts'] == 'nv_msgs_py/PhotonCounts'
    assert topics['/diagnostics'] == 'diagnostic_msgs/DiagnosticArray'
    assert len(topics) == 9


def test_every_path_of_the_layout_exists(layout):
    topics = readme_topics()
    checked = 0
    for panel, path, numeric in layout_paths(layout):
        field_type = resolve(path, topics)
        if numeric:
            assert field_type in NUMERIC, f'{panel}: {path} is a {field_type}, not a number'
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize('path', [
    pytest.param('/nv/estimate.mean_kelvin', id='unknown-field'),
    pytest.param('/nv/estimates.mean_k', id='unknown-topic'),
    pytest.param('/nv/counts.count_histogram.x', id='into-an-array'),
])
def test_a_wrong_path_is_caught(path):
    with pytest.raises(AssertionError):
        resolve(path, readme_topics())


def test_the_layout_shows_the_experiment(layout):
    paths = {path for _, path, _ in layout_paths(layout)}
    for needed in ('/nv/estimate.mean_k', '/nv/estimate.credible_low_k',
                   '/nv/estimate.credible_high_k', '/nv/temperature.temperature',
                   '/nv/sim/true_temperature.temperature', '/nv/fisher.info_per_second_k2_s',
                   '/nv/fisher.eta_t_k_sqrt_hz', '/nv/counts.total_photons',
                   '/nv/program.program_id', '/diagnostics'):
        assert needed in paths
    kinds = {panel.split('!')[0] for panel in layout['configById']}
    assert {'Plot', 'StateTransitions', 'DiagnosticSummary', 'RawMessages'} <= kinds


def test_the_panel_tree_uses_every_panel_once(layout):
    leaves = layout_leaves(layout['layout'])
    assert sorted(leaves) == sorted(layout['configById'])


def test_the_layout_is_installed_with_the_package(layout):
    installed = Path(get_package_share_directory('nv_recording')) / 'foxglove' / LAYOUT.name
    assert json.loads(installed.read_text(encoding='utf-8')) == layout
