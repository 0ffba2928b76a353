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
(w) The suite across hosts: bytes per batch on the wire, per topic, and the CPU of each host.

The test bed of ``tests/ros/test_several_hosts.py`` (``tests/ros/netns.py``: three network
namespaces on a bridge, multicast discovery on the test subnet, data over UDP): set-up hosts
``setup1`` (nv0) and ``setup2`` (nv1) run a sequencer and a simulated backend each at the
launch defaults (1000-shot batches in real time, closed loop), ``analysis`` both estimators and
recorders. After both start gates and ``WARMUP_S``, over ``--window`` seconds: the bytes each
host's interface sent and received (``ip -s link``: every RTPS packet, discovery and
acknowledgements included) per batch and per second, the batches recorded, the CPU seconds of
every process of each host (``/proc``), then per topic the CDR bytes per batch from the bags
(the payload alone). Needs root and ``source scripts/env.sh``; not in ``run_all.py``; ~1 min.
Results go to ``bench/results/bench_hosts.json``.
"""

import _common  # noqa: F401
from _ros import cpu_seconds

import argparse  # noqa: I100, I202
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests' / 'ros'))     # the tests' test bed
from netns import HostNet  # noqa: E402, I100

DOMAIN_ID = os.environ.get('NV_BENCH_DOMAIN', '131')
WARMUP_S = 5.0
SENSORS = {'setup1': 'nv0', 'setup2': 'nv1'}


def _suite(net, host, log, *args):
    from ament_index_python.packages import get_package_prefix

    exe = Path(get_package_prefix('nv_bringup')) / 'lib' / 'nv_bringup' / 'nv-suite'
    env = net.env({**os.environ, 'ROS_DOMAIN_ID': DOMAIN_ID})
    return subprocess.Popen(net.argv(host, [str(exe), *args]), env=env,
                            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)


def _wait_for(path, text, timeout=120.0):
    deadline = time.monotonic() + timeout
    while text not in path.read_text(errors='replace'):
        if time.monotonic() > deadline:
            raise SystemExit(f'{text!r} not in {path} after {timeout} s')
        time.sleep(0.1)


def _cpu(net, host):
    total = 0.0
    for pid in net.pids(host):
        try:
            total += cpu_seconds(pid)
        except (FileNotFoundError, ProcessLookupError):
            pass
    return total


def _topic_bytes(bag_dir, start_ns, end_ns):
    """Return {topic: (messages, CDR bytes)} of a bag's messages logged in [start, end)."""
    from mcap.reader import make_reader
    from nv_recording import bag

    out = {}
    for path in bag.mcap_paths(bag_dir):
        with open(path, 'rb') as fh:
            for _, channel, message in make_reader(fh).iter_messages():
                if start_ns <= message.log_time < end_ns:
                    count, size = out.get(channel.topic, (0, 0))
                    out[channel.topic] = (count + 1, size + len(message.data))
    return out


def main():
    """Run the three hosts, measure one window, write the results."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--window', type=float, default=20.0, help='seconds measured')
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix='nv-bench-hosts-'))
    record = scratch / 'rec'
    common = ('--record', str(record), '--discovery-range', 'SUBNET')
    results = {'window_s': args.window, 'hosts': {}, 'topics': {}}
    with HostNet(['setup1', 'setup2', 'analysis'], tag='b') as net:
        logs = {h: open(scratch / f'{h}.log', 'wb') for h in net.hosts}
        analysis = _suite(net, 'analysis', logs['analysis'], '--namespace', 'nv0',
                          '--namespace', 'nv1', '--roles', 'estimator,recorder', *common)
        _wait_for(scratch / 'analysis.log', 'started nv1/estimator')
        setups = [_suite(net, host, logs[host], '--namespace', ns, '--roles',
                         'sequencer,sim_backend', *common) for host, ns in SENSORS.items()]
        for host in SENSORS:
            _wait_for(scratch / f'{host}.log', 'start gate open')
        time.sleep(WARMUP_S)
        before = {h: (net.counters(h), _cpu(net, h)) for h in net.hosts}
        start_ns, t0 = time.time_ns(), time.monotonic()
        time.sleep(args.window)
        wall = time.monotonic() - t0
        end_ns = time.time_ns()
        after = {h: (net.counters(h), _cpu(net, h)) for h in net.hosts}
        for process in setups:
            process.send_signal(signal.SIGINT)
        for process in setups:
            process.wait(timeout=60)
        analysis.send_signal(signal.SIGINT)
        analysis.wait(timeout=60)
    batches = {}
    for host, ns in SENSORS.items():
        topics = _topic_bytes(record / ns, start_ns, end_ns)
        batches[host] = topics.get(f'/{ns}/counts', (0, 0))[0]
        for topic, (count, size) in sorted(topics.items()):
            name = topic.replace(f'/{ns}/', '<ns>/')
            row = results['topics'].setdefault(name, {'messages_per_batch': [],
                                                      'cdr_bytes_per_batch': []})
            row['messages_per_batch'].append(round(count / max(batches[host], 1), 4))
            row['cdr_bytes_per_batch'].append(round(size / max(batches[host], 1), 1))
    total_batches = sum(batches.values())
    for host in net.hosts:
        (c0, cpu0), (c1, cpu1) = before[host], after[host]
        own = batches.get(host, total_batches)
        results['hosts'][host] = {
            'batches_per_s': round(own / wall, 1),
            'tx_bytes_per_batch': round((c1['tx_bytes'] - c0['tx_bytes']) / max(own, 1), 1),
            'rx_bytes_per_batch': round((c1['rx_bytes'] - c0['rx_bytes']) / max(own, 1), 1),
            'tx_kbytes_per_s': round((c1['tx_bytes'] - c0['tx_bytes']) / wall / 1e3, 1),
            'rx_kbytes_per_s': round((c1['rx_bytes'] - c0['rx_bytes']) / wall / 1e3, 1),
            'tx_packets_per_batch': round((c1['tx_packets'] - c0['tx_packets']) / max(own, 1),
                                          2),
            'cores': round((cpu1 - cpu0) / wall, 3)}
    for host, row in results['hosts'].items():
        print(f'{host}: {row}', flush=True)
    for topic, row in results['topics'].items():
        print(f'{topic}: {row}', flush=True)
    out = ROOT / 'bench' / 'results' / 'bench_hosts.json'
    out.write_text(json.dumps(results, indent=1) + '\n')
    print(f'written {out}')


if __name__ == '__main__':
    main()
