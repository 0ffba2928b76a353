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
ROS plumbing shared by the suite's nodes: parameters, ``--help``, health, the main loop.

A node declares its parameters from a table ``name -> ParameterSpec(default, description,
bounds, read_only)`` with :func:`declare_parameters`: one ``ParameterDescriptor`` each (with
the description, the integer or floating-point range and the read-only flag), and an optional
check of the values together (``check(values)`` raises an :class:`nv_core.errors.FieldError`
naming the parameter, e.g. "prior_low_k must be below prior_high_k"). The same rules apply to
the start-up values (``--ros-args -p``, a parameter file) and to every later set-parameters
request: rclpy checks type, range and read-only, then ``check`` sees the values as they would
be after the change. A bad start-up value (wrong type, out of range, failing ``check``) raises
:class:`InvalidParameterError`, which :func:`run_node` reports as one line and exit code 2.

An executable's ``main`` is one call to :func:`run_node`: SIGINT and SIGTERM only set a stop
flag (rclpy's own handlers shut the context down from another thread, which races with the
executor; an exception raised by the handler would land inside a running callback and leave its
work half done, e.g. a batch published without its truth), the executor waits at most
:data:`SPIN_PERIOD_S` so that the flag is acted upon promptly, between two callbacks; then the
node waits (at most :data:`FLUSH_TIMEOUT_S`) for its reliable subscribers to acknowledge what
it published, logs :data:`RELEASING`, and is destroyed and rclpy shut down whatever happened.
(A signal during the node's construction stops it once constructed.) SIGUSR1 writes the stack
of every thread to stderr (:mod:`faulthandler`) and the node runs on: what ``nv-suite`` asks a
node for that does not stop, before it kills it.
The executor is rclpy's events executor (:func:`make_executor`;
``NV_EXECUTOR=single_threaded`` for rclpy's single-threaded one). With ``fast_discovery`` (the
recorder and the backends) the participant announces itself every 0.1 s
(:mod:`nv_bridge.discovery`), so that short-lived publishers are matched.
"""

import argparse
import faulthandler
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Dict, List, Mapping, NamedTuple, Optional, Sequence, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nv_bridge.discovery import ANNOUNCEMENT_PERIOD_S, use_fast_discovery
from nv_core.errors import FieldError
from nv_core.threads import limit_blas_threads
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

#: The environment variable that chooses the executor of :func:`run_node`.
EXECUTOR_VARIABLE = 'NV_EXECUTOR'
#: Its values: rclpy's events executor (the default) or its single-threaded executor.
EXECUTORS = ('events', 'single_threaded')
#: Longest wait of the executor [s]: how soon a SIGINT or SIGTERM is acted upon.
SPIN_PERIOD_S = 0.1
#: Exit code of a node started with an invalid parameter (as argparse's for a bad option).
EXIT_INVALID_PARAMETER = 2


class ParameterSpec(NamedTuple):
    """One declared parameter: its default (which fixes its type), description and range."""

    default: Any
    description: str
    bounds: Optional[Tuple[float, float]] = None
    read_only: bool = False


#: A node's parameters: name -> spec (a plain ``(default, description, bounds)`` tuple too).
ParameterTable = Mapping[str, ParameterSpec]
#: A check of a node's parameter values together; raises ``FieldError(name, reason)``.
ParameterCheck = Callable[[Dict[str, Any]], None]


class InvalidParameterError(FieldError):
    """A parameter value is refused (``field`` is the parameter's name)."""


def _spec(spec: Any) -> ParameterSpec:
    return spec if isinstance(spec, ParameterSpec) else ParameterSpec(*spec)


def parameter_type_name(default: Any) -> str:
    """ROS name of the parameter type fixed by ``default`` (``integer``, ``double``, ...)."""
    return Parameter.Type.from_parameter_value(default).name.lower()


def parameter_descriptor(spec: Any) -> ParameterDescriptor:
    """Return a descriptor with the description, the range and the read-only flag."""
    spec = _spec(spec)
    descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.bounds is not None:
        low, high = spec.bounds
        if isinstance(spec.default, int) and not isinstance(spec.default, bool):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                     step=1)]
        else:
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return descriptor


def _rclpy_text(error: Exception, name: str) -> str:
    # rclpy's ParameterException appends ': <name>' to its message; drop the repetition.
    text = str(error)
    return text[:-len(f': {name}')] if text.endswith(f': {name}') else text


def parameter_values(node: Node, table: ParameterTable) -> Dict[str, Any]:
    """Return the current values of the parameters of ``table``."""
    return {name: node.get_parameter(name).value for name in table}


def declare_parameters(node: Node, table: ParameterTable,
                       check: Optional[ParameterCheck] = None) -> Dict[str, Any]:
    """
    Declare every parameter of ``table`` once, check the start-up values, guard later changes.

    Returns the start-up values. Raises :class:`InvalidParameterError` naming the parameter
    if a start-up value has the wrong type, is out of range, or fails ``check``; the node is
    then destroyed first, so that a node constructed in-process (composition, tests) does not
    stay in the DDS graph after its constructor failed.
    """
    try:
        return _declare_parameters(node, table, check)
    except InvalidParameterError:
        node.destroy_node()
        raise


def _declare_parameters(node: Node, table: ParameterTable,
                        check: Optional[ParameterCheck]) -> Dict[str, Any]:
    for name, spec in table.items():
        spec = _spec(spec)
        try:
            node.declare_parameter(name, spec.default, parameter_descriptor(spec))
        except InvalidParameterTypeException as error:
            raise InvalidParameterError(
                name, f'expected a value of type {parameter_type_name(spec.default)} '
                f'(e.g. {name}:={spec.default!r}); {_rclpy_text(error, name)}') from None
        except InvalidParameterValueException as error:
            raise InvalidParameterError(
                name, f'expected a value in {list(spec.bounds or ())}; '
                f'{_rclpy_text(error, name)}') from None
    values = parameter_values(node, table)
    if check is not None:
        try:
            check(dict(values))
        except FieldError as error:
            raise InvalidParameterError(error.field, error.reason) from None
    node.add_on_set_parameters_callback(
        lambda parameters: check_new_values(node, table, check, parameters))
    return values


def check_new_values(node: Node, table: ParameterTable, check: Optional[ParameterCheck],
                     parameters: List[Parameter]) -> SetParametersResult:
    """Set-parameters callback: ``check`` the values as they would be after the change."""
    if check is None:
        return SetParametersResult(successful=True)
    values = parameter_values(node, table)
    values.update({p.name: p.value for p in parameters if p.name in table})
    try:
        check(values)
    except FieldError as error:
        return SetParametersResult(successful=False, reason=str(error))
    return SetParametersResult(successful=True)


#: Most messages :func:`drain` takes after the one the executor handed over.
DRAIN_LIMIT = 100


def drain(subscription: Any, on_message: Callable[[Any], None],
          limit: int = DRAIN_LIMIT) -> int:
    """
    Take up to ``limit`` more messages that wait in ``subscription``; return how many.

    Each goes to ``on_message(msg)`` in the order received, in the calling thread. Called
    from the subscription's own callback, it spares each waiting message a round through the
    executor (rclpy rebuilds its wait set and wraps each callback in a task: ~0.3-0.5 ms per
    message here, more than an estimator's update). Timers and other callbacks run after it
    returns, within ``limit`` messages.
    """
    taken = 0
    while taken < limit:
        with subscription.handle:
            got = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        if got is None:
            break
        on_message(got[0])
        taken += 1
    return taken


def health(node: Node, level: bytes, message: str, hardware_id: str) -> DiagnosticArray:
    """Return a one-status ``DiagnosticArray`` describing ``node`` (for ``/diagnostics``)."""
    array = DiagnosticArray()
    array.header.stamp = node.get_clock().now().to_msg()
    array.status = [DiagnosticStatus(level=level, name=node.get_fully_qualified_name(),
                                     message=message, hardware_id=hardware_id)]
    return array


def parameter_help(table: ParameterTable) -> str:
    """One line per parameter: name, type, default, range, read-only, description."""
    lines = ['parameters (set with --ros-args -p name:=value):']
    for name, spec in table.items():
        spec = _spec(spec)
        facts = [parameter_type_name(spec.default), f'default {spec.default!r}']
        if spec.bounds is not None:
            facts.append(f'range [{spec.bounds[0]!r}, {spec.bounds[1]!r}]')
        if spec.read_only:
            facts.append('read at start-up only')
        lines.append(f'  {name} ({", ".join(facts)}): {spec.description}')
    return '\n'.join(lines)


def parse_help(program: str, description: str, table: ParameterTable,
               argv: List[str]) -> argparse.Namespace:
    """Parse the non-ROS arguments: ``--help`` lists the parameters, one per line."""
    parser = argparse.ArgumentParser(prog=program, description=description,
                                     epilog=parameter_help(table),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    return parser.parse_args(argv)


#: Set by SIGINT / SIGTERM: the node stops between two callbacks, never inside one.
_STOP = threading.Event()


def _request_stop(signum: int, frame: object) -> None:
    # Only a flag: an exception raised here would land inside a running callback (e.g.
    # between the two publications of one batch) and leave its work half done.
    _STOP.set()


#: Longest wait for the subscribers to acknowledge what a stopping node published [s].
FLUSH_TIMEOUT_S = 1.0
#: The start of the line a stopping node logs once its publishers are flushed, before it
#: destroys its node and shuts rclpy down (``nv-suite`` reads it: see its stop).
RELEASING = 'releasing ROS resources'


def flush_publishers(node: Node, timeout_s: float = FLUSH_TIMEOUT_S,
                     deadline: Optional[float] = None) -> bool:
    """
    Wait until every reliable subscriber has acknowledged what ``node`` published.

    A stopping node (SIGINT, SIGTERM) otherwise exits with its last messages still in flight,
    and a subscriber (a recorder) may miss them. Waits at most ``timeout_s`` in all (or until
    the ``time.monotonic()`` ``deadline``, one for several nodes of a process); returns
    whether everything was acknowledged.
    """
    deadline = time.monotonic() + timeout_s if deadline is None else deadline
    done = True
    for publisher in list(node.publishers):
        left = max(0.0, deadline - time.monotonic())
        done = publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and done
    return done


def executor_choice(choice: Optional[str] = None) -> str:
    """Return ``choice`` or ``$NV_EXECUTOR`` (default ``events``); ``ValueError`` if unknown."""
    choice = choice if choice is not None else os.environ.get(EXECUTOR_VARIABLE) or 'events'
    if choice not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_VARIABLE}={choice!r} is not one of {", ".join(EXECUTORS)}')
    return choice


def make_executor(choice: Optional[str] = None, context: Optional[Any] = None) -> Any:
    """
    Return the executor a node runs in: ``choice``, else ``$NV_EXECUTOR``, else ``events``.

    ``context``: the rclpy context (default: rclpy's default context).

    ``events``: rclpy's ``EventsExecutor`` (``rclpy.experimental``, in C++ since rclpy 7.1.5
    of Jazzy): the middleware's callbacks queue the ready entities, and no wait set is rebuilt
    in Python at every wake-up, which is most of rclpy's cost per message (an empty
    publisher / subscriber pair at 230 messages/s: 1.30 ms of CPU per message with the
    single-threaded executor, 0.58 ms with this one: bench (s)). Like the single-threaded
    executor it runs one callback at a time. ``single_threaded``:
    ``rclpy.executors.SingleThreadedExecutor`` (the fallback: an rclpy without the events
    executor uses it, and so does a user who sets ``NV_EXECUTOR=single_threaded``). Anything
    else raises ``ValueError``.
    """
    if executor_choice(choice) == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


class Component(NamedTuple):
    """
    One of the suite's nodes as a loadable unit: what ``main`` runs, and what a container runs.

    ``factory(**node_options)`` constructs the node (``cli_args=[...]`` gives it its own
    ``--ros-args``: name, namespace, parameter files, ``-p``); ``program``, ``description`` and
    ``parameters`` are its ``--help``; ``fast_discovery`` and ``fatal_errors`` as in
    :func:`run_node`; ``on_stop(node, executor)`` runs once the loop has stopped, before the
    publishers are flushed (the recorder takes what its subscriptions still hold). A node
    package lists its component in the entry point group ``nv_bridge.components`` under its
    executable's name (:mod:`nv_bridge.container` loads it from there).
    """

    factory: Callable[..., Node]
    program: str
    description: str
    parameters: ParameterTable
    fast_discovery: bool = False
    fatal_errors: Tuple[type, ...] = ()
    on_stop: Optional[Callable[[Node, Any], None]] = None


def run_component(component: Component, args: Optional[List[str]] = None) -> int:
    """Run ``component`` as its own process (its executable's ``main``); return the exit code."""
    argv = sys.argv if args is None else args
    parse_help(component.program, component.description, component.parameters,
               remove_ros_args(argv)[1:])
    return run_nodes([(component.factory, {})], program=component.program, init_args=argv,
                     on_stop=[component.on_stop], fatal_errors=component.fatal_errors,
                     fast_discovery=component.fast_discovery)


def _spin_until(executor: Any, stop: threading.Event) -> None:
    while rclpy.ok() and not stop.is_set():
        executor.spin_once(timeout_sec=SPIN_PERIOD_S)


def run_node(node_factory: Callable[[], Node], *, program: str, description: str,
             parameters: ParameterTable, args: Optional[List[str]] = None,
             body: Optional[Callable[[Node, SingleThreadedExecutor, threading.Event], None]]
             = None,
             fatal_errors: Tuple[type, ...] = (), fast_discovery: bool = False) -> int:
    """
    Run one node until SIGINT or SIGTERM (or until ``body`` returns); return the exit code.

    ``body(node, executor, stop)``, when given, replaces the default loop (spin until
    ``stop`` is set); it must look at ``stop`` between its steps and return soon after it is
    set. An error of a type in ``fatal_errors`` (raised by the factory or the body) is logged
    as fatal, in one line, and gives exit code :data:`EXIT_INVALID_PARAMETER`, as an invalid
    parameter does. Either way the node's reliable subscribers are given
    :data:`FLUSH_TIMEOUT_S` to acknowledge what it published before it is destroyed.
    In a node whose modules have loaded numpy (those on nv_core's numerics: sequencer,
    backends, estimator) BLAS is limited to one thread first
    (:func:`nv_core.threads.limit_blas_threads`: their linear algebra is tiny; an explicit
    ``OPENBLAS_NUM_THREADS`` or similar wins); the others (recorder, player) do not load it.
    The executor is :func:`make_executor`'s (``$NV_EXECUTOR``; an unknown value is one line
    on stderr and exit code :data:`EXIT_INVALID_PARAMETER`).
    ``fast_discovery``: load the suite's Fast DDS profile first
    (:func:`nv_bridge.discovery.use_fast_discovery`; a profile file of the user's wins), and
    say on the log which.
    """
    argv = sys.argv if args is None else args
    parse_help(program, description, parameters, remove_ros_args(argv)[1:])
    return run_nodes([(node_factory, {})], program=program, init_args=argv, body=body,
                     fatal_errors=fatal_errors, fast_discovery=fast_discovery)


def _stop_hooked_last(nodes: Sequence[Node],
                      on_stop: Sequence[Optional[Callable[[Node, Any], None]]],
                      executor: Any) -> None:
    # run_nodes' stop: the timers of the nodes without a hook cancelled (no batch, program or
    # report of theirs after the stop; what they take from messages already received, an
    # estimate, still goes to the bag) and their publishers flushed (within one
    # FLUSH_TIMEOUT_S for all), then the hooks, in order. The nodes stay in the executor:
    # rclpy's events executor can crash when spun after remove_node (seen: a SIGSEGV in the
    # recorders' drain of two of four containers at one stop; rclpy issue #1644's family).
    hooks = list(on_stop) + [None] * (len(nodes) - len(on_stop))
    if not any(hooks):
        return
    if not all(hooks):
        for node, hook in zip(nodes, hooks):
            if hook is None:
                for timer in list(node.timers):
                    timer.cancel()
        deadline = time.monotonic() + FLUSH_TIMEOUT_S
        for node, hook in zip(nodes, hooks):
            if hook is None:
                flush_publishers(node, deadline=deadline)
    for node, hook in zip(nodes, hooks):
        if hook is not None:
            hook(node, executor)


def run_nodes(entries: Sequence[Tuple[Callable[..., Node], Dict[str, Any]]], *, program: str,
              init_args: List[str],
              body: Optional[Callable[[Node, Any, threading.Event], None]] = None,
              on_stop: Sequence[Optional[Callable[[Node, Any], None]]] = (),
              fatal_errors: Tuple[type, ...] = (), fast_discovery: bool = False) -> int:
    """
    Run the nodes ``factory(**options)`` of ``entries`` in one executor; return the exit code.

    What :func:`run_node` does for one node, for several in one process (one rclpy context,
    so one DDS participant, and one executor: :mod:`nv_bridge.container`): ``init_args`` go to
    ``rclpy.init`` (global ROS arguments); the nodes are constructed in order (one that fails
    destroys those before it), spun until SIGINT or SIGTERM (``body`` as in :func:`run_node`,
    for a single node), then ``on_stop[i](node_i, executor)`` of each; then the publishers of
    every node are flushed (all within one :data:`FLUSH_TIMEOUT_S`), then each node says
    :data:`RELEASING` and all are destroyed (a supervisor may kill the process once it reads
    that: by then nothing is in flight).

    Nodes with a stop hook (a recorder's drain) stop last: first the timers of the nodes
    without one are cancelled (no batch of a backend, no program of a sequencer after the
    stop) and their publishers are flushed, then the hooks run, so that a recorder in the same
    process takes everything the others published, their last messages included. The hooks
    also run when a callback raised (a bug: the exception is raised again after the stop), so
    that such a recorder still drains and finishes its bag.
    """
    try:
        choice = executor_choice()
    except ValueError as error:
        print(f'{program}: {error}', file=sys.stderr)
        return EXIT_INVALID_PARAMETER
    if 'numpy' in sys.modules:
        limit_blas_threads()
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    profile = use_fast_discovery() if fast_discovery else None
    rclpy.init(args=init_args, signal_handler_options=SignalHandlerOptions.NO)
    _STOP.clear()
    signal.signal(signal.SIGINT, _request_stop)
    signal.signal(signal.SIGTERM, _request_stop)
    nodes: List[Node] = []
    exit_code = 0
    try:
        for factory, options in entries:
            nodes.append(factory(**options))
        if fast_discovery:
            nodes[0].get_logger().info(
                f'discovery: announcing this participant every {ANNOUNCEMENT_PERIOD_S:g} s '
                f'({profile})' if profile else
                "discovery: the environment's Fast DDS profile or RMW, not the suite's")
        executor = make_executor(choice)
        for node in nodes:
            executor.add_node(node)
        try:
            if body is not None:
                body(nodes[0], executor, _STOP)
            else:
                _spin_until(executor, _STOP)
        finally:
            _stop_hooked_last(nodes, on_stop, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except InvalidParameterError as error:
        rclpy.logging.get_logger(program).fatal(f'invalid parameter {error}')
        exit_code = EXIT_INVALID_PARAMETER
    except fatal_errors as error:
        rclpy.logging.get_logger(program).fatal(f'cannot run: {error}')
        exit_code = EXIT_INVALID_PARAMETER
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        for node in nodes:
            node.get_logger().info('shutting down')
        # All within one FLUSH_TIMEOUT_S (a reader stopping at the same time, another
        # process's recorder, never acknowledges: the stop is not held up once per node).
        deadline = time.monotonic() + FLUSH_TIMEOUT_S
        delivered = [flush_publishers(node, deadline=deadline) for node in nodes]
        # What they published is with their subscribers (or was given the time): the rest
        # only releases resources (a supervisor that must kill the process now loses nothing).
        for node, done in zip(nodes, delivered):
            node.get_logger().info(
                f'{RELEASING} (' + ('every message acknowledged' if done else
                                    f'not every message acknowledged within {FLUSH_TIMEOUT_S} s')
                + ')')
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return exit_code
