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
Drive a managed (lifecycle) node through its services, as ``ros2 lifecycle get/set`` does.

:class:`LifecycleClient` calls ``<node>/get_state`` and ``<node>/change_state``
(``lifecycle_msgs``) from a node of the caller's, spinning the caller's executor; the tests
and ``python -m nv_bridge.lifecycle`` use it. The command (no ros2cli needed, which the pip
install does not have)::

    python -m nv_bridge.lifecycle get /nv/nv_pulse_streamer
    python -m nv_bridge.lifecycle set /nv/nv_pulse_streamer configure
    python -m nv_bridge.lifecycle up /nv/nv_pulse_streamer      # configure, then activate

``get`` prints the state's label (``unconfigured``, ``inactive``, ``active``, ``finalized``),
``set`` and ``up`` the state reached; each waits ``--timeout`` seconds (default 10) for the
node's services. Exit code 0, 1 if a transition failed (the node says why on its log and
``/diagnostics``), 2 on bad input or a node that does not answer (one line on stderr).
``nv-suite --backend pulse_streamer`` runs ``up`` for its driver at each start.
"""

import argparse
import sys
import time
from typing import List, Optional

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.node import Node

#: The transitions by the label ``ros2 lifecycle set`` takes.
TRANSITIONS = {
    'configure': Transition.TRANSITION_CONFIGURE,
    'cleanup': Transition.TRANSITION_CLEANUP,
    'activate': Transition.TRANSITION_ACTIVATE,
    'deactivate': Transition.TRANSITION_DEACTIVATE,
    'shutdown': Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
}
#: ``shutdown`` from each primary state (the state machine has one transition per state).
SHUTDOWN_FROM = {
    'unconfigured': Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
    'inactive': Transition.TRANSITION_INACTIVE_SHUTDOWN,
    'active': Transition.TRANSITION_ACTIVE_SHUTDOWN,
}
EXIT_FAILED = 1
EXIT_INVALID = 2


class LifecycleError(RuntimeError):
    """The node did not answer in time (its services are absent or it is busy)."""


class LifecycleClient:
    """Get and change the state of the managed node ``target`` (its fully qualified name)."""

    def __init__(self, node: Node, target: str) -> None:
        self.target = target
        self._node = node
        self._get = node.create_client(GetState, f'{target}/get_state')
        self._change = node.create_client(ChangeState, f'{target}/change_state')

    def _call(self, client, request, executor, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise LifecycleError(f'{client.srv_name} is not served (is {self.target} '
                                     f'a running managed node?)')
            executor.spin_once(timeout_sec=0.05)
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=max(
            0.0, deadline - time.monotonic()))
        if not future.done():
            raise LifecycleError(f'{client.srv_name}: no answer within {timeout_s:g} s')
        return future.result()

    def state(self, executor, timeout_s: float = 10.0) -> str:
        """Return the label of the node's current state."""
        return self._call(self._get, GetState.Request(), executor, timeout_s).current_state.label

    def change(self, transition: str, executor, timeout_s: float = 10.0) -> bool:
        """Request ``transition`` (a label of :data:`TRANSITIONS`); return whether it succeeded."""
        if transition not in TRANSITIONS:
            raise ValueError(f'unknown transition {transition!r}: expected one of '
                             f'{sorted(TRANSITIONS)}')
        transition_id = TRANSITIONS[transition]
        if transition == 'shutdown':
            state = self.state(executor, timeout_s)
            if state not in SHUTDOWN_FROM:
                return False
            transition_id = SHUTDOWN_FROM[state]
        request = ChangeState.Request()
        request.transition.id = transition_id
        return bool(self._call(self._change, request, executor, timeout_s).success)

    def bring_up(self, executor, timeout_s: float = 10.0) -> str:
        """Configure (if unconfigured), then activate (if inactive); return the state reached."""
        state = self.state(executor, timeout_s)
        if state == 'unconfigured' and self.change('configure', executor, timeout_s):
            state = 'inactive'
        if state == 'inactive' and self.change('activate', executor, timeout_s):
            state = 'active'
        return self.state(executor, timeout_s) if state != 'active' else state


class _ArgumentError(Exception):
    """A bad command line (one line on stderr, exit code 2)."""


class _Parser(argparse.ArgumentParser):

    def error(self, message: str) -> None:          # one line, exit code 2 (main's)
        raise _ArgumentError(message)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog='python -m nv_bridge.lifecycle',
                     description='Get or change the state of a managed (lifecycle) node.')
    parser.add_argument('verb', choices=('get', 'set', 'up'))
    parser.add_argument('node', help='fully qualified node name, e.g. /nv/nv_pulse_streamer')
    parser.add_argument('transition', nargs='?', default='',
                        help=f'with set: one of {", ".join(TRANSITIONS)}')
    parser.add_argument('--timeout', type=float, default=10.0, metavar='S',
                        help='seconds to wait for the node (default 10)')
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Run the command (see the module docstring); return the exit code."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    try:
        args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
        if args.verb == 'set' and args.transition not in TRANSITIONS:
            raise _ArgumentError(f'set: expected a transition of {list(TRANSITIONS)}, got '
                                 f'{args.transition!r}')
        if not args.node.startswith('/'):
            raise _ArgumentError(f'expected a fully qualified node name (/ns/name), got '
                                 f'{args.node!r}')
        if not args.timeout > 0.0:
            raise _ArgumentError(f'--timeout: expected seconds > 0, got {args.timeout!r}')
    except _ArgumentError as error:
        print(f'nv_bridge.lifecycle: {error}', file=sys.stderr)
        return EXIT_INVALID
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('nv_lifecycle_client', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        client = LifecycleClient(node, args.node)
        if args.verb == 'get':
            print(client.state(executor, args.timeout))
            return 0
        if args.verb == 'set':
            ok = client.change(args.transition, executor, args.timeout)
            print(client.state(executor, args.timeout))
            return 0 if ok else EXIT_FAILED
        state = client.bring_up(executor, args.timeout)
        print(state)
        return 0 if state == 'active' else EXIT_FAILED
    except LifecycleError as error:
        print(f'nv_bridge.lifecycle: {error}', file=sys.stderr)
        return EXIT_INVALID
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
