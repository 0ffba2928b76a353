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
Whose programs a backend runs, and whose programs the counts carry: the pure decisions.

ROS-free (nv_core only), so that the rules are tested without processes. A backend runs a
program only if its sender, the node of the publisher that sent it (found from the publisher's
GID in the ROS graph), is one of its ``program_sources``:

- a name without a leading ``/`` is relative to the backend's namespace: ``nv_sequencer`` in
  ``/nv`` is ``/nv/nv_sequencer`` (the default: the sequencer of the backend's own stack);
- a name with a leading ``/`` is absolute: ``/nv_test_probe``, ``/lab/scripts/scan``;
- ``*`` alone trusts any sender.

:func:`sender_of` finds the node of a GID among the graph's endpoints (duck-typed: anything
with ``node_name``, ``node_namespace`` and ``endpoint_gid``, as rclpy's ``TopicEndpointInfo``).
:func:`played_from` tells the sequencer whether the program embedded in a count batch is one it
issued, as a backend plays it.

This guards against a mistake (a script on the same domain publishing on the wrong
namespace), not against an adversary: node names are not authenticated without DDS-Security.
"""

from dataclasses import dataclass
import math
import re
from typing import Any, Iterable, Optional, Sequence, Tuple

from nv_core.errors import FieldError
from nv_core.programs import PulseProgram

#: The parameter of a backend that lists its trusted senders.
PARAMETER = 'program_sources'
#: The rejection's field in ``ProgramStatus`` for a program from an untrusted sender.
FIELD = 'source'
#: ``program_sources`` entry that trusts every sender.
ANY_SOURCE = '*'
#: Default of ``program_sources``: the sequencer of the backend's own namespace.
DEFAULT_SOURCES: Tuple[str, ...] = ('nv_sequencer',)
#: Node name and namespace the ROS graph reports before it knows an endpoint's node.
UNKNOWN_NAMES = ('_NODE_NAME_UNKNOWN_', '_NODE_NAMESPACE_UNKNOWN_')
#: Largest change of ``tau_s`` a backend makes when it plays a program on its clock [s].
PLAYED_TAU_TOLERANCE_S = 1e-9

_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')


def fully_qualified_name(namespace: str, name: str) -> str:
    """Return ``'/ns/name'`` of a node (``'/name'`` in the root namespace)."""
    return namespace.rstrip('/') + '/' + name


def resolve_source(name: str, namespace: str) -> str:
    """
    Return the fully qualified node name of one ``program_sources`` entry.

    Relative names resolve in ``namespace`` (the backend's); raises
    :class:`~nv_core.errors.FieldError` (field ``program_sources``) for a name that is not a
    ROS node name (tokens of letters, digits and underscores, not starting with a digit).
    """
    text = str(name).strip()
    absolute = text.startswith('/')
    tokens = text.strip('/').split('/')
    if not text or not all(_TOKEN.fullmatch(token) for token in tokens):
        raise FieldError(PARAMETER, 'expected node names such as nv_sequencer or /lab/nv/seq '
                         f"(relative to the backend's namespace without a leading /), or "
                         f"['{ANY_SOURCE}'] for any sender, got {name!r}")
    if absolute:
        return '/' + '/'.join(tokens)
    return fully_qualified_name(namespace or '/', '/'.join(tokens))


@dataclass(frozen=True)
class ProgramSources:
    """
    The senders whose programs a backend runs.

    Attributes
    ----------
    nodes
        Fully qualified node names (``/nv/nv_sequencer``); empty if :attr:`any_sender`.
    any_sender
        True for ``['*']``: every sender is trusted.

    """

    nodes: Tuple[str, ...]
    any_sender: bool = False

    @classmethod
    def from_parameter(cls, names: Sequence[str], namespace: str) -> 'ProgramSources':
        """
        Return the sources of a ``program_sources`` value for a backend in ``namespace``.

        ``['*']`` trusts any sender; ``*`` among other names, or an empty list, is refused
        (:class:`~nv_core.errors.FieldError`, field ``program_sources``).
        """
        names = [str(n).strip() for n in names]
        if ANY_SOURCE in names:
            if len(names) > 1:
                raise FieldError(PARAMETER, f"expected ['{ANY_SOURCE}'] alone (any sender) or "
                                 f'node names, got {names!r}')
            return cls((), any_sender=True)
        if not names:
            raise FieldError(PARAMETER, f"expected at least one node name (['{ANY_SOURCE}']: "
                             'any sender)')
        resolved = []
        for name in names:
            node = resolve_source(name, namespace)
            if node not in resolved:
                resolved.append(node)
        return cls(tuple(resolved))

    def trusts(self, node: Optional[str]) -> bool:
        """Return whether programs from ``node`` (a fully qualified name, None: unknown) run."""
        return self.any_sender or (node is not None and node in self.nodes)

    def describe(self) -> str:
        """Return ``'any sender'`` or the trusted names, e.g. ``'/nv/nv_sequencer'``."""
        return 'any sender' if self.any_sender else ', '.join(self.nodes)

    def refusal(self, sender: Optional[str], gid: bytes, waited_s: float) -> FieldError:
        """
        Return the rejection (field ``source``) of a program from ``sender``.

        ``sender`` None: the graph did not name the publisher of ``gid`` within ``waited_s``.
        """
        if sender is None:
            who = (f'a publisher the ROS graph did not name within {waited_s:g} s '
                   f'(GID {gid_text(gid)})')
        else:
            who = f'node {sender}'
        return FieldError(FIELD, f'program from {who}, which is not a trusted source '
                          f'(program_sources: {self.describe()})')


def gid_key(gid: Iterable[int]) -> bytes:
    """Return a GID (a list of byte values, or bytes) as ``bytes``, for comparison."""
    return bytes(bytearray(gid))


def gid_text(gid: Iterable[int]) -> str:
    """Return a GID as hex text, dot-separated as ``ros2 topic info -v`` prints it."""
    return '.'.join(f'{b:02x}' for b in gid_key(gid))


def sender_of(gid: Iterable[int], endpoints: Iterable[Any]) -> Optional[str]:
    """
    Return the fully qualified name of the node whose endpoint has ``gid``.

    ``endpoints`` are the graph's publishers of the topic. None if no endpoint has the GID
    (discovery has not reached this node yet) or the graph does not know its node yet.
    """
    key = gid_key(gid)
    for endpoint in endpoints:
        if gid_key(endpoint.endpoint_gid) != key:
            continue
        name, namespace = str(endpoint.node_name), str(endpoint.node_namespace)
        if not name or name in UNKNOWN_NAMES or namespace in UNKNOWN_NAMES:
            return None
        return fully_qualified_name(namespace or '/', name)
    return None


def played_from(issued: PulseProgram, ran: PulseProgram, *,
                tau_tolerance_s: float = PLAYED_TAU_TOLERANCE_S) -> bool:
    """
    Return whether ``ran`` (embedded in counts) is ``issued`` as a backend plays it.

    A backend may lengthen the idle time (``t_dose_s``: the duty-cycle stretch, a device's
    lead pad) and round ``tau_s`` to its clock (by at most ``tau_tolerance_s``); every other
    field must be equal.
    """
    if ran.content_hash() == issued.content_hash():
        return True
    if ran.t_dose_s < issued.t_dose_s or not math.isclose(
            ran.tau_s, issued.tau_s, rel_tol=0.0, abs_tol=tau_tolerance_s):
        return False
    try:
        back = ran.replace(tau_s=issued.tau_s, t_dose_s=issued.t_dose_s)
    except FieldError:
        return False
    return back.content_hash() == issued.content_hash()
