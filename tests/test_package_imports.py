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
The packages' import rules, read from their source (ast), so that nodes meet only on topics.

- No node package (nv_sequencer, nv_sim_backend, nv_estimator, nv_pulse_streamer) imports another
  node package:
  what they share lives in nv_bridge.
- nv_bridge imports no node package.
- nv_core imports nothing of ROS (rclpy, the message packages, nv_bridge).

Every ``.py`` file of a package is parsed, its launch file and tests included; imports inside
functions and ``importlib.import_module('...')`` / ``__import__('...')`` with a literal name
count too. The checker is tested on synthetic sources, so that it can fail.
"""

import ast
from pathlib import Path
from typing import Iterator, List, Set, Tuple

import pytest

SRC = Path(__file__).resolve().parents[1] / 'ros_ws' / 'src'
NODE_PACKAGES = ('nv_sequencer', 'nv_sim_backend', 'nv_estimator', 'nv_pulse_streamer')
#: What nv_core must never import (nothing of ROS).
ROS_MODULES = ('rclpy', 'nv_msgs_py', 'nv_bridge', 'rosidl_runtime_py', 'rcl_interfaces',
               'std_msgs', 'diagnostic_msgs', 'sensor_msgs', 'builtin_interfaces', 'launch',
               'launch_ros', 'ament_index_python') + NODE_PACKAGES
EXCLUDED_PARTS = {'build', 'install', 'log', '__pycache__'}


def imported_modules(source: str, filename: str = '<source>') -> Iterator[Tuple[int, str]]:
    """Yield (line, top-level module name) of every import in ``source``."""
    tree = ast.parse(source, filename=filename)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name.split('.')[0]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                yield node.lineno, node.module.split('.')[0]
        elif isinstance(node, ast.Call) and node.args and \
                isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')
            if name in ('import_module', '__import__'):
                yield node.lineno, node.args[0].value.split('.')[0]


def forbidden_imports(source: str, forbidden: Set[str], filename: str = '<source>') -> List[str]:
    """Return ``'file:line imports module'`` for each import of a module in ``forbidden``."""
    return [f'{filename}:{line} imports {module}'
            for line, module in imported_modules(source, filename) if module in forbidden]


def python_files(package: str, src: Path = SRC) -> List[Path]:
    """Every .py file of a source package (build products excluded)."""
    root = src / package
    return [path for path in sorted(root.rglob('*.py'))
            if not set(path.relative_to(root).parts) & EXCLUDED_PARTS
            and not any(part.endswith('.egg-info') for part in path.relative_to(root).parts)]


def violations(package: str, forbidden: Set[str], src: Path = SRC) -> List[str]:
    found = []
    for path in python_files(package, src):
        found += forbidden_imports(path.read_text(encoding='utf-8'), forbidden,
                                   str(path.relative_to(src)))
    return found


class TestThePackages:

    @pytest.mark.parametrize('package', NODE_PACKAGES)
    def test_node_package_imports_no_other_node_package(self, package):
        assert python_files(package)
        assert violations(package, set(NODE_PACKAGES) - {package}) == []

    @pytest.mark.parametrize('package', NODE_PACKAGES)
    def test_node_package_uses_the_bridge(self, package):
        modules = {module for path in python_files(package)
                   for _, module in imported_modules(path.read_text(encoding='utf-8'))}
        assert 'nv_bridge' in modules

    def test_bridge_imports_no_node_package(self):
        assert python_files('nv_bridge')
        assert violations('nv_bridge', set(NODE_PACKAGES)) == []

    def test_bridge_records_import_nothing_of_ros(self):
        source = (SRC / 'nv_bridge' / 'nv_bridge' / 'records.py').read_text(encoding='utf-8')
        assert forbidden_imports(source, set(ROS_MODULES) - {'nv_bridge'}) == []

    def test_core_imports_nothing_of_ros(self):
        assert len(python_files('nv_core')) > 5
        assert violations('nv_core', set(ROS_MODULES)) == []

    @pytest.mark.parametrize('package', NODE_PACKAGES + ('nv_bridge',))
    def test_package_xml_declares_the_bridge_messages_and_core(self, package):
        text = (SRC / package / 'package.xml').read_text(encoding='utf-8')
        for dependency in ('nv_bridge', 'nv_msgs_py', 'nv_core'):
            if dependency != package:
                assert f'<exec_depend>{dependency}</exec_depend>' in text

    def test_sequencer_declares_the_nodes_its_launch_file_starts(self):
        text = (SRC / 'nv_sequencer' / 'package.xml').read_text(encoding='utf-8')
        for package in ('nv_sim_backend', 'nv_estimator'):
            assert f'<exec_depend>{package}</exec_depend>' in text


OFFENDING = [
    pytest.param('from nv_sequencer.conversions import program_to_msg\n', 1, id='from-import'),
    pytest.param('import nv_sequencer.node_runtime as rt\n', 1, id='import-as'),
    pytest.param('import os, nv_sequencer\n', 1, id='import-list'),
    pytest.param('def f():\n    from nv_sequencer import x\n    return x\n', 2, id='in-function'),
    pytest.param('import importlib\nm = importlib.import_module("nv_sequencer.conversions")\n',
                 2, id='import-module'),
    pytest.param('m = __import__("nv_sequencer")\n', 1, id='dunder-import'),
]


class TestTheChecker:

    @pytest.mark.parametrize('source, line', OFFENDING)
    def test_detects_an_offending_import(self, source, line):
        found = forbidden_imports(source, {'nv_sequencer'}, 'fake.py')
        assert found == [f'fake.py:{line} imports nv_sequencer']

    @pytest.mark.parametrize('source', [
        pytest.param('from nv_bridge.conversions import program_to_msg\n', id='bridge'),
        pytest.param('import nv_sequencer_tools\n', id='longer-name'),
        pytest.param('from . import nv_sequencer\n', id='relative'),
        pytest.param('text = "import nv_sequencer"\n', id='string'),
    ])
    def test_allows_what_is_not_a_peer_import(self, source):
        assert forbidden_imports(source, {'nv_sequencer'}) == []

    def test_fails_on_a_synthetic_node_package(self, tmp_path):
        package = tmp_path / 'nv_estimator' / 'nv_estimator'
        package.mkdir(parents=True)
        (package / 'estimator_node.py').write_text(
            'from nv_sim_backend.sim_backend_node import SimBackendNode\n', encoding='utf-8')
        assert violations('nv_estimator', {'nv_sim_backend'}, tmp_path) == [
            'nv_estimator/nv_estimator/estimator_node.py:1 imports nv_sim_backend']
