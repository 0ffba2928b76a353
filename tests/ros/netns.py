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
A test bed of several "hosts" on one machine: Linux network namespaces on a bridge.

:class:`HostNet` makes one network namespace per host (``nvt<tag>_<host>``), each with its own
interface ``eth0`` and address ``10.231.<net>.<k>/24`` in a subnet of the test's own, and a
switch namespace (``nvt<tag>_sw``) whose bridge joins the hosts' veth peers (``p<k>``). The
multicast route of each host (224.0.0.0/4, for DDS discovery) points at its ``eth0``; there is
no default route, so nothing can be sent outside the test subnet, and the machine's own network
namespace is never touched. A link goes down and up at the switch (:meth:`HostNet.link`); the
bytes a host's interface sent and received are read from its counters
(:meth:`HostNet.counters`). Processes run in a host with :meth:`HostNet.argv` (``ip netns
exec``); :meth:`HostNet.close` kills what still runs in the namespaces and deletes them.

DDS in the hosts: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (multicast discovery on the test
subnet) and ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (:data:`HOST_ENVIRONMENT`): the namespaces
share this machine's ``/dev/shm``, and Fast DDS would otherwise carry data between "hosts"
through shared memory, past the links.
"""

import json
import os
import signal
import subprocess
import time
from typing import Dict, List, Optional, Sequence

#: The environment of every process in a host (see the module docstring).
HOST_ENVIRONMENT = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                    'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
INTERFACE = 'eth0'


class NetnsUnavailable(RuntimeError):
    """Network namespaces cannot be made here (not root, no ``ip``): the tests skip."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check,
                          timeout=30)


class HostNet:
    """Hosts ``names`` on one bridge (see the module docstring); a context manager."""

    def __init__(self, names: Sequence[str], tag: Optional[str] = None) -> None:
        if os.geteuid() != 0:
            raise NetnsUnavailable('network namespaces need root (ip netns add)')
        self.tag = tag or str(os.getpid() % 100000)
        self.net = os.getpid() % 250
        self.switch = f'nvt{self.tag}_sw'
        self.hosts: Dict[str, str] = {name: f'nvt{self.tag}_{name}' for name in names}
        self.addresses: Dict[str, str] = {}
        self._ports: Dict[str, str] = {}
        try:
            self._make()
        except (OSError, subprocess.CalledProcessError) as error:
            self.close()
            detail = getattr(error, 'stderr', '') or str(error)
            raise NetnsUnavailable(f'cannot make network namespaces: {detail.strip()}') \
                from None

    def _make(self) -> None:
        # Namespaces of this tag left by a run that was killed before its close: ours, gone.
        existing = _ip('netns', 'list', check=False).stdout.split()
        for ns in list(self.hosts.values()) + [self.switch]:
            if ns in existing:
                _ip('netns', 'del', ns, check=False)
        _ip('netns', 'add', self.switch)
        _ip('-n', self.switch, 'link', 'add', 'br0', 'type', 'bridge')
        _ip('-n', self.switch, 'link', 'set', 'br0', 'up')
        for k, (name, ns) in enumerate(self.hosts.items(), start=1):
            port = f'p{k}'
            _ip('netns', 'add', ns)
            _ip('link', 'add', INTERFACE, 'netns', ns, 'type', 'veth', 'peer', 'name', port,
                'netns', self.switch)
            _ip('-n', self.switch, 'link', 'set', port, 'master', 'br0')
            _ip('-n', self.switch, 'link', 'set', port, 'up')
            address = f'10.231.{self.net}.{k}'
            _ip('-n', ns, 'addr', 'add', f'{address}/24', 'dev', INTERFACE)
            _ip('-n', ns, 'link', 'set', INTERFACE, 'up')
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', INTERFACE)
            self.addresses[name] = address
            self._ports[name] = port

    def __enter__(self) -> 'HostNet':
        return self

    def __exit__(self, *_) -> None:
        self.close()

    def argv(self, host: str, argv: Sequence[str]) -> List[str]:
        """Return the command line that runs ``argv`` in ``host``."""
        return ['ip', 'netns', 'exec', self.hosts[host], *argv]

    def env(self, base: Dict[str, str]) -> Dict[str, str]:
        """Return ``base`` with :data:`HOST_ENVIRONMENT`."""
        return {**base, **HOST_ENVIRONMENT}

    def link(self, host: str, up: bool) -> None:
        """Take the link of ``host`` down or up (at the switch: the host sees no carrier)."""
        _ip('-n', self.switch, 'link', 'set', self._ports[host], 'up' if up else 'down')

    def counters(self, host: str) -> Dict[str, int]:
        """Return the bytes and packets ``host``'s interface sent and received."""
        shown = json.loads(_ip('-n', self.hosts[host], '-s', '-j', 'link', 'show', 'dev',
                               INTERFACE).stdout)[0]['stats64']
        return {'tx_bytes': shown['tx']['bytes'], 'rx_bytes': shown['rx']['bytes'],
                'tx_packets': shown['tx']['packets'], 'rx_packets': shown['rx']['packets']}

    def pids(self, host: str) -> List[int]:
        """Return the processes running in ``host``."""
        done = _ip('netns', 'pids', self.hosts[host], check=False)
        return [int(p) for p in done.stdout.split()]

    def close(self) -> None:
        """Kill what runs in the namespaces, then delete them (the veths go with them)."""
        for ns in list(self.hosts.values()) + [self.switch]:
            done = _ip('netns', 'pids', ns, check=False)
            for pid in done.stdout.split():
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
        deadline = time.monotonic() + 10.0
        for ns in list(self.hosts.values()) + [self.switch]:
            while _ip('netns', 'pids', ns, check=False).stdout.split() \
                    and time.monotonic() < deadline:
                time.sleep(0.05)
            _ip('netns', 'del', ns, check=False)
