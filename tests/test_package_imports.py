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

- No node package (nv_sequencer, nv_sim_backend, nv_estimator, nv_recording, nv_pulse_streamer)
  imports another node package: what they share lives in nv_bridge (the estimator's ROS-free
  settings and stream rules, ``nv_bridge.streams``, used by nv_recording's replay too).
- nv_bringup starts every node (it is the only package whose package.xml depends on all of
  them) and imports none of them.
- nv_bridge imports no node package; its ``from_msg`` (MCAP replay) and ``program_sources``
  (the trust rules) import nothing of ROS.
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
NODE_PACKAGES = ('nv_sequencer', 'nv_sim_backend', 'nv_estimator', 'nv_recording',
                 'nv_pulse_streamer')
#: Allowed imports between node packages: (importer, module); none.
ALLOWED: Set[Tuple[str, str]] = set()
#: What nv_core must never import (nothing of ROS).
ROS_MODULES = ('rclpy', 'nv_msgs_py', 'nv_bridge', 'rosidl_runtime_py', 'rcl_interfaces',
               'std_msgs', 'diagnostic_msgs', 'sensor_msgs', 'builtin_interfaces', 'launch',
               'launch_ros', 'ament_index_python') + NODE_PACKAGES
EXCLUDED_PARTS = {'build', 'install', 'log', '__pycache__'}


def imported_names(source: str, filename: str = '<source>') -> Iterator[Tuple[int, str]]:
    """Yield (line, full dotted module name) of every import in ``source``."""
    tree = ast.parse(source, filename=filename)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                if node.module.count('.') == 0:
                    # ``from pkg import module``: each name may be a module of pkg.
                    for alias in node.names:
                        yield node.lineno, f'{node.module}.{alias.name}'
                else:
                    yield node.lineno, node.module
        elif isinstance(node, ast.Call) and node.args and \
                isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')
            if name in ('import_module', '__import__'):
                yield node.lineno, node.args[0].value


def imported_modules(source: str, filename: str = '<source>') -> Iterator[Tuple[int, str]]:
    """Yield (line, top-level module name) of every import in ``source``."""
    for line, name in imported_names(source, filename):
        yield line, name.split('.')[0]


def forbidden_imports(source: str, forbidden: Set[str], filename: str = '<source>',
                      allowed: Set[str] = frozenset()) -> List[str]:
    """Return ``'file:line imports module'`` for each import of a module in ``forbidden``."""
    return [f'{filename}:{line} imports {name.split(".")[0]}'
            for line, name in imported_names(source, filename)
            if name.split('.')[0] in forbidden and name not in allowed]


def python_files(package: str, src: Path = SRC) -> List[Path]:
    """Every .py file of a source package (build products excluded)."""
    root = src / package
    return [path for path in sorted(root.rglob('*.py'))
            if not set(path.relative_to(root).parts) & EXCLUDED_PARTS
            and not any(part.endswith('.egg-info') for part in path.relative_to(root).parts)]


def violations(package: str, forbidden: Set[str], src: Path = SRC) -> List[str]:
    allowed = {module for importer, module in ALLOWED if importer == package}
    found = []
    for path in python_files(package, src):
        found += forbidden_imports(path.read_text(encoding='utf-8'), forbidden,
                                   str(path.relative_to(src)), allowed)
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

    def test_bringup_imports_no_node_package(self):
        assert python_files('nv_bringup')
        assert violations('nv_bringup', set(NODE_PACKAGES)) == []

    def test_bringup_is_the_only_package_that_depends_on_every_node_package(self):
        def depends_on_all(package):
            text = (SRC / package / 'package.xml').read_text(encoding='utf-8')
            return all(f'<exec_depend>{node}</exec_depend>' in text for node in NODE_PACKAGES)

        packages = sorted(p.parent.name for p in SRC.glob('*/package.xml'))
        assert [p for p in packages if depends_on_all(p)] == ['nv_bringup']

    def test_bridge_imports_no_node_package(self):
        assert python_files('nv_bridge')
        assert violations('nv_bridge', set(NODE_PACKAGES)) == []

    @pytest.mark.parametrize('module', ['from_msg.py', 'program_sources.py'])
    def test_bridge_ros_free_modules_import_nothing_of_ros(self, module):
        source = (SRC / 'nv_bridge' / 'nv_bridge' / module).read_text(encoding='utf-8')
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

    def test_node_package_depends_on_no_other_node_package_but_the_allowed(self):
        for package in NODE_PACKAGES:
            text = (SRC / package / 'package.xml').read_text(encoding='utf-8')
            allowed = {module.split('.')[0] for importer, module in ALLOWED
                       if importer == package}
            for other in set(NODE_PACKAGES) - {package} - allowed:
                assert f'<exec_depend>{other}</exec_depend>' not in text, (package, other)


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
        pytest.param('from nv_bridge.to_msg import program_to_msg\n', id='bridge'),
        pytest.param('import nv_sequencer_tools\n', id='longer-name'),
        pytest.param('from . import nv_sequencer\n', id='relative'),
        pytest.param('text = "import nv_sequencer"\n', id='string'),
    ])
    def test_allows_what_is_not_a_peer_import(self, source):
        assert forbidden_imports(source, {'nv_sequencer'}) == []

    def test_allowed_module_passes_and_its_siblings_do_not(self):
        source = ('from nv_estimator.streams import lab_span\n'
                  'from nv_estimator import streams\n'
                  'from nv_estimator import estimator_node\n'
                  'import nv_estimator.estimator_node\n')
        assert forbidden_imports(source, {'nv_estimator'}, 'fake.py',
                                 {'nv_estimator.streams'}) == [
            'fake.py:3 imports nv_estimator', 'fake.py:4 imports nv_estimator']

    def test_fails_on_a_synthetic_node_package(self, tmp_path):
        package = tmp_path / 'nv_estimator' / 'nv_estimator'
        package.mkdir(parents=True)
        (package / 'estimator_node.py').write_text(
            'from nv_sim_backend.sim_backend_node import SimBackendNode\n', encoding='utf-8')
        assert violations('nv_estimator', {'nv_sim_backend'}, tmp_path) == [
            'nv_estimator/nv_estimator/estimator_node.py:1 imports nv_sim_backend']
