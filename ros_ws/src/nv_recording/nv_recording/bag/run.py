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

"""The suite's run metadata: parameters, seeds, package versions and the git commit."""

import importlib.metadata
import json
import os
import subprocess
from typing import Any, Dict, Iterable, Mapping, Optional
import xml.etree.ElementTree as ElementTree

from nv_recording.bag.constants import PathLike
from nv_recording.bag.definitions import share_dirs
from nv_recording.bag.layout import custom_data_strings


def package_version(package: str,
                    search_paths: Optional[Iterable[PathLike]] = None) -> str:
    """Return the version of a Python distribution or of an ament package; '' if unknown."""
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        pass
    for share in share_dirs(search_paths):
        manifest = share / package / 'package.xml'
        if manifest.is_file():
            try:
                version = ElementTree.parse(manifest).getroot().findtext('version')
            except ElementTree.ParseError:
                continue
            return (version or '').strip()
    return ''


def package_versions(packages: Iterable[str]) -> Dict[str, str]:
    """Return ``{package: version}`` of the packages whose version is known."""
    versions = {name: package_version(name) for name in packages}
    return {name: version for name, version in versions.items() if version}


def git_commit(path: Optional[PathLike] = None) -> str:
    """Return the git commit of the work tree at ``path`` (+ ``-dirty``), '' when unknown."""
    where = os.fspath(path) if path is not None else os.getcwd()
    try:
        commit = subprocess.run(['git', '-C', where, 'rev-parse', 'HEAD'], capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(['git', '-C', where, 'status', '--porcelain',
                                '--untracked-files=no'], capture_output=True, text=True,
                               timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ''
    return commit + ('-dirty' if dirty else '') if commit else ''


def run_metadata(parameters: Optional[Mapping[str, Mapping[str, Any]]] = None,
                 seeds: Optional[Mapping[str, Any]] = None,
                 versions: Optional[Mapping[str, str]] = None, commit: str = '',
                 **extra: Any) -> Dict[str, str]:
    """
    Return the suite's run metadata as an MCAP metadata record's map (strings).

    ``parameters``: ``{node: {name: value}}``; ``seeds``: ``{node or name: seed}``;
    ``versions``: ``{package: version}``; ``commit``: the git commit ('' when unknown);
    ``extra``: more keys (e.g. ``recorder``, ``started_utc``). Each value is JSON text (a
    string stays as is), so the map is also valid ``custom_data``.
    """
    data: Dict[str, Any] = {
        'parameters': dict(parameters or {}), 'seeds': dict(seeds or {}),
        'versions': dict(versions or {}), 'git_commit': commit,
    }
    data.update(extra)
    return custom_data_strings(data)


def decode_run_metadata(data: Mapping[str, str]) -> Dict[str, Any]:
    """Return the values of a :func:`run_metadata` map (JSON text parsed where it is JSON)."""
    decoded: Dict[str, Any] = {}
    for key, value in data.items():
        try:
            decoded[key] = json.loads(value)
        except ValueError:
            decoded[key] = value
    return decoded
