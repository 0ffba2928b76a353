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
The live view (``nv-live``): the suite's topics to a Foxglove WebSocket client.

A client of the protocol (``foxglove_client``: ``websockets`` + the Foxglove ops, CDR decoded
with rosbags from the advertised ``ros2msg`` schema) subscribes to the channels of a running
suite: every estimate the recorder's bag holds while the client is subscribed reaches it, with
the same values, and with the schema text the bag carries; every topic the shipped Foxglove
layout uses is served by ``nv-demo --live``; a client that subscribes late gets the latched
program; bad parameters and a port taken are one line and exit code 2. Every test uses a free
port of its own, so tests in parallel never collide.
"""

import dataclasses
import json
import logging
import signal
import socket
import subprocess

from ament_index_python.packages import get_package_prefix
from foxglove_client import FoxgloveClient, free_port
from nv_core.errors import FieldError
from nv_recording.live import check_parameters, PARAMETERS, resolve_topics
from nv_recording.live_server import check_port, LiveServer, SDK_CLIENT_LOGGER, websocket_url
import pytest
from rosbags.highlevel import AnyReader
from test_foxglove_layout import LAYOUT, layout_paths, readme_topics

#: Estimates the client must receive in the suite's run (~1 s of the suite at its defaults).
ESTIMATES = 40
TIMEOUT_S = 40.0


def layout_topics():
    """Return the topics the shipped layout shows (those of its message paths)."""
    layout = json.loads(LAYOUT.read_text(encoding='utf-8'))
    topics = readme_topics()
    used = set()
    for _, path, _ in layout_paths(layout):
        used |= {t for t in topics if path == t or path.startswith(t + '.')}
    return used


def as_plain(value):
    """Return a rosbags message as nested plain values (dicts, lists), for comparison."""
    if dataclasses.is_dataclass(value):
        return {f.name: as_plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if not f.name.startswith('__')}
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [as_plain(v) for v in value]
    return value


def bag_messages(bag_dir, topic):
    """Return ``(schema text, [decoded message, ...])`` of ``topic`` in the bag, by rosbags."""
    with AnyReader([bag_dir]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        assert connections, f'{topic} not in the bag'
        decoded = [reader.deserialize(raw, c.msgtype)
                   for c, _, raw in reader.messages(connections=connections)]
        return connections[0].msgdef.data, decoded


STRING_SCHEMA = 'string data\n'


def string_cdr(text):
    """Return the CDR of a ``std_msgs/msg/String`` (little-endian header, length, NUL)."""
    data = text.encode() + b'\0'
    return b'\x00\x01\x00\x00' + len(data).to_bytes(4, 'little') + data


@pytest.fixture
def server():
    live = LiveServer(port=0)
    yield live
    live.stop()


class TestLiveServer:
    """The server alone (no ROS): channels, messages, the latched message, the heal."""

    def test_a_client_decodes_what_is_published(self, server):
        server.advertise('/nv/text', 'std_msgs/msg/String', STRING_SCHEMA)
        client = FoxgloveClient(server.url)
        try:
            client.wait_until(lambda: server.subscriptions() == (1, 1), TIMEOUT_S,
                              'the subscription')
            for i in range(5):
                assert server.publish('/nv/text', string_cdr(f'm{i}'), 1000 + i)
            client.wait_until(lambda: client.count('/nv/text') == 5, TIMEOUT_S, '5 messages')
            got = client.messages('/nv/text')
            assert [t for t, _ in got] == [1000, 1001, 1002, 1003, 1004]
            assert [client.decode('/nv/text', m).data for _, m in got] == [
                'm0', 'm1', 'm2', 'm3', 'm4']
            channel = client.advertised()['/nv/text']
            assert (channel['encoding'], channel['schemaName'], channel['schemaEncoding'],
                    channel['schema']) == ('cdr', 'std_msgs/msg/String', 'ros2msg',
                                           STRING_SCHEMA)
        finally:
            client.close()
        assert server.sent == 5

    def test_nothing_is_sent_without_a_subscriber(self, server):
        server.advertise('/nv/text', 'std_msgs/msg/String', STRING_SCHEMA)
        assert not server.publish('/nv/text', string_cdr('x'), 1)
        assert server.sent == 0

    def test_a_latched_topic_gives_its_last_message_to_a_new_subscriber(self, server):
        server.advertise('/nv/program', 'std_msgs/msg/String', STRING_SCHEMA, latched=True)
        server.advertise('/nv/text', 'std_msgs/msg/String', STRING_SCHEMA)
        server.publish('/nv/program', string_cdr('first'), 1)
        server.publish('/nv/program', string_cdr('current'), 2)
        server.publish('/nv/text', string_cdr('gone'), 3)
        client = FoxgloveClient(server.url)
        try:
            client.wait_until(lambda: client.count('/nv/program') == 1, TIMEOUT_S,
                              'the latched message')
            assert client.decode('/nv/program',
                                 client.messages('/nv/program')[0][1]).data == 'current'
            assert client.count('/nv/text') == 0
        finally:
            client.close()

    def test_a_refused_subscription_is_healed_by_a_new_advertisement(self, server):
        server.advertise('/nv/text', 'std_msgs/msg/String', STRING_SCHEMA)
        client = FoxgloveClient(server.url)
        try:
            client.wait_until(lambda: server.subscriptions() == (1, 1), TIMEOUT_S,
                              'the subscription')
            old_id = client.advertised()['/nv/text']['id']
            # What the SDK logs when it refuses a subscription (its advertise race).
            logging.getLogger(SDK_CLIENT_LOGGER).error(
                'Client 127.0.0.1:1 attempted to subscribe to unknown channel: %d', old_id)
            assert server.heal() == ['/nv/text']
            assert server.heal() == []
            client.wait_until(lambda: client.advertised().get('/nv/text', {}).get('id')
                              not in (None, old_id), TIMEOUT_S, 'the new advertisement')
            client.wait_until(lambda: server.subscriptions() == (1, 1), TIMEOUT_S,
                              'the subscription of the new channel')
            server.publish('/nv/text', string_cdr('after'), 7)
            client.wait_until(lambda: client.count('/nv/text') == 1, TIMEOUT_S, 'a message')
            assert client.decode('/nv/text', client.messages('/nv/text')[0][1]).data == 'after'
        finally:
            client.close()
        assert server.healed == 1

    def test_a_taken_port_is_refused(self, server):
        with pytest.raises(RuntimeError, match='cannot listen on ws://127.0.0.1:'):
            LiveServer(port=server.port)


class TestParameters:

    def test_the_defaults_are_the_apps_default_connection(self):
        assert PARAMETERS['address'].default == '127.0.0.1'
        assert PARAMETERS['port'].default == 8765
        assert websocket_url('127.0.0.1', 8765) == 'ws://127.0.0.1:8765'
        assert websocket_url('::1', 9000) == 'ws://[::1]:9000'

    @pytest.mark.parametrize('address', ['127.0.0.1', '0.0.0.0', '::1', '192.168.1.20'])
    def test_an_ip_address_is_accepted(self, address):
        check_parameters({'address': address, 'namespace_filter': '',
                          'latched_topics': ['program']})

    @pytest.mark.parametrize('port, address, expected', [
        pytest.param(None, '', ['port:=8765', 'port:=8766'], id='defaults'),
        pytest.param(9000, '0.0.0.0', ['port:=9000', 'port:=9001'], id='given'),
        pytest.param(0, '', ['port:=0', 'port:=0'], id='any-free-port'),
    ])
    def test_each_stack_of_several_gets_a_port_of_its_own(self, port, address, expected):
        from nv_bringup.supervisor import suite_commands

        commands = suite_commands(['nv0', 'nv1'], None, live=True, live_port=port,
                                  live_address=address)
        lives = [commands['nv0/live'], commands['nv1/live']]
        assert [[a for a in argv if a.startswith('port:=')] for argv in lives] == [
            [e] for e in expected]
        assert all((f'address:={address}' in argv) == bool(address) for argv in lives)
        assert 'nv0/live' not in suite_commands(['nv0'], None)

    def test_relative_latched_topics_are_under_the_namespace(self):
        assert resolve_topics(['program', '/other/x'], '/nv') == {'/nv/program', '/other/x'}


class TestParameterErrors:

    @pytest.mark.parametrize('address', [
        pytest.param('localhost:8765', id='with-port'),
        pytest.param('not-an-address', id='name'),
        pytest.param('256.1.1.1', id='out-of-range'),
        pytest.param('', id='empty'),
    ])
    def test_a_bad_address_names_the_parameter(self, address):
        with pytest.raises(FieldError) as caught:
            check_parameters({'address': address, 'namespace_filter': '',
                              'latched_topics': []})
        assert caught.value.field == 'address'

    @pytest.mark.parametrize('port', [-1, 65536, True])
    def test_a_bad_port_names_the_parameter(self, port):
        with pytest.raises(FieldError) as caught:
            check_port(port)
        assert caught.value.field == 'port'

    @pytest.mark.parametrize('args, parameter', [
        pytest.param(('-p', 'port:=70000'), 'port', id='port-out-of-range'),
        pytest.param(('-p', 'port:=-1'), 'port', id='port-negative'),
        pytest.param(('-p', 'address:=not-an-ip'), 'address', id='bad-address'),
        pytest.param(('-p', 'namespace_filter:=nv'), 'namespace_filter', id='relative-ns'),
    ])
    def test_the_node_refuses_a_bad_parameter_in_one_line(self, ros_processes, args,
                                                          parameter):
        node = ros_processes.start('nv_recording', 'nv-live', *args)
        assert node.popen.wait(timeout=TIMEOUT_S) == 2
        fatal = [line for line in node.log().splitlines() if 'FATAL' in line]
        assert len(fatal) == 1 and f'invalid parameter {parameter}' in fatal[0], node.log()

    def test_a_port_in_use_is_one_line_and_exit_code_2(self, ros_processes):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
            taken.bind(('127.0.0.1', 0))
            taken.listen(1)
            port = taken.getsockname()[1]
            node = ros_processes.start('nv_recording', 'nv-live', '-p', f'port:={port}')
            assert node.popen.wait(timeout=TIMEOUT_S) == 2
        fatal = [line for line in node.log().splitlines() if 'FATAL' in line]
        assert len(fatal) == 1 and 'cannot listen on ws://127.0.0.1:' in fatal[0], node.log()

    @pytest.mark.parametrize('args, text', [
        pytest.param(('--live', '--live-port', '70000'), '--live-port: expected a TCP port',
                     id='port'),
        pytest.param(('--live', '--live-address', 'here'), '--live-address: expected an IP',
                     id='address'),
        pytest.param(('--live-port', '9000'), 'need --live', id='without-live'),
    ])
    def test_nv_suite_refuses_bad_live_options(self, ros_domain, args, text):
        exe = f'{get_package_prefix("nv_bringup")}/lib/nv_bringup/nv-suite'
        done = subprocess.run([exe, '--no-record', *args], env=ros_domain.env,
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2
        assert text in done.stderr


def test_a_client_that_subscribes_later_gets_the_latched_program(ros_processes, ros_probe):
    from nv_msgs_py.msg import PulseProgram
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    port = free_port()
    live = ros_processes.start('nv_recording', 'nv-live', '-p', f'port:={port}')
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    publisher = ros_probe.publisher(PulseProgram, '/nv/program', latched)
    publisher.publish(PulseProgram(program_id='latched-1', protocol='ramsey', depth=1))
    ros_probe.spin_until(lambda: 'serving /nv/program' in live.log(), TIMEOUT_S,
                         'nv-live serving /nv/program')
    client = FoxgloveClient(websocket_url('127.0.0.1', port), topics=['/nv/program'])
    try:
        client.wait_until(lambda: client.count('/nv/program') >= 1, TIMEOUT_S,
                          'the latched program')
        decoded = client.decode('/nv/program', client.messages('/nv/program')[0][1])
        assert (decoded.program_id, decoded.protocol, decoded.depth) == ('latched-1',
                                                                         'ramsey', 1)
    finally:
        client.close()


def test_a_client_receives_every_estimate_of_the_recording(run_suite, tmp_path):
    port = free_port()
    record = tmp_path / 'rec'
    run = run_suite('--live', '--live-port', str(port), '--record', str(record))
    client = FoxgloveClient(websocket_url('127.0.0.1', port), timeout=TIMEOUT_S)
    try:
        assert client.subprotocol == 'foxglove.sdk.v1'
        client.wait_until(lambda: client.count('/nv/estimate') >= ESTIMATES, TIMEOUT_S,
                          f'{ESTIMATES} estimates')
    finally:
        client.close()
    received = [client.decode('/nv/estimate', payload)
                for _, payload in client.messages('/nv/estimate')]
    advertised = client.advertised()
    assert run.stop() == 0, run.log()[-3000:]
    schema, recorded = bag_messages(record / 'nv', '/nv/estimate')
    # The schema the app is given is the one the recorder writes into the bag.
    assert advertised['/nv/estimate']['schemaName'] == 'nv_msgs_py/msg/TemperatureEstimate'
    assert advertised['/nv/estimate']['schema'] == schema
    # Every estimate of the recording from the first the client received to its last, in
    # order, decoded to the same values: the client is served at the estimator's rate.
    recorded = [as_plain(m) for m in recorded]
    received = [as_plain(m) for m in received]
    start = recorded.index(received[0])
    assert recorded[start:start + len(received)] == received
    assert len({r['shots_used'] for r in received}) == len(received)


def test_the_demo_with_live_serves_every_topic_of_the_layout(ros_domain, tmp_path):
    wanted = layout_topics()
    assert {'/nv/estimate', '/nv/program', '/diagnostics'} <= wanted
    port = free_port()
    exe = f'{get_package_prefix("nv_bringup")}/lib/nv_bringup/nv-demo'
    log = open(tmp_path / 'nv-demo.log', 'wb')
    demo = subprocess.Popen([exe, '--quiet', '--live', '--live-port', str(port), '--out',
                             str(tmp_path / 'run'), '--lab-duration', '40', '--time-scale',
                             '6', '--status-period', '2'], env=ros_domain.env, cwd=tmp_path,
                            stdout=log, stderr=subprocess.STDOUT)
    client = None
    try:
        client = FoxgloveClient(websocket_url('127.0.0.1', port), timeout=TIMEOUT_S)
        client.wait_until(lambda: all(client.count(t) for t in wanted), TIMEOUT_S * 2,
                          f'a message on every topic of the layout {sorted(wanted)}')
        advertised = client.advertised()
        assert wanted <= set(advertised)
        for topic in wanted:
            channel = advertised[topic]
            assert channel['encoding'] == 'cdr' and channel['schemaEncoding'] == 'ros2msg'
            assert channel['schemaName'] == readme_topics()[topic].replace('/', '/msg/')
            client.decode(topic, client.messages(topic)[-1][1])
    finally:
        if client is not None:
            client.close()
        if demo.poll() is None:
            demo.send_signal(signal.SIGINT)
        demo.wait(timeout=120)
        log.close()
