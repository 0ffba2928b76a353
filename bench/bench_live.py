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
(v) The live view's CPU at the suite's rate: ``nv-live`` beside the recorder, from /proc.

``nv-suite --live`` at the launch defaults (``nv_suite.yaml``: closed loop, 1000 shots, real
time, recording on) on its own ``ROS_DOMAIN_ID`` (``NV_BENCH_DOMAIN``, 129) with localhost
discovery and the live view on a free port. Clients of the Foxglove WebSocket protocol in this
process (``tests/ros/foxglove_client.py``: ``websockets`` + the protocol, the tests' client):
one subscribed to ``/nv/counts`` only counts the batches throughout. After the start gate and
``WARMUP_S``, two windows of ``WINDOW_S``: with that client alone, then with a second client
subscribed to every channel (what the Foxglove app with the layout asks for, and more). Per
window: the CPU seconds (``/proc/<pid>/stat``, utime + stime) of every node, the live view's
and the recorder's (which takes the same topics the same way and writes them to disk) printed
as a fraction of a core and per batch; the messages the second client received per topic.
Needs ``source scripts/env.sh``; not in ``run_all.py``; ~1 min. Results go to
``bench/results/bench_live.json``.
"""

import _common
from _ros import cpu_seconds

import argparse  # noqa: I100, I202
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
# The tests' client of the protocol (one client for both).
sys.path.insert(0, str(ROOT / 'tests' / 'ros'))
from foxglove_client import FoxgloveClient, free_port  # noqa: E402, I100

DOMAIN_ID = os.environ.get('NV_BENCH_DOMAIN', '129')
WARMUP_S = 5.0
WINDOW_S = 20.0


def window(pids, seconds, batches_now):
    """Return (wall s, CPU s per role, batches) over a window of ``seconds``."""
    cpu0 = {role: cpu_seconds(pid) for role, pid in pids.items()}
    b0, start = batches_now(), time.monotonic()
    time.sleep(seconds)
    wall = time.monotonic() - start
    cpu = {role: cpu_seconds(pid) - cpu0[role] for role, pid in pids.items()}
    return wall, cpu, batches_now() - b0


def describe(label, wall, cpu, batches):
    """Return the record of one window and print it."""
    record = {'window_s': round(wall, 2), 'batches': batches,
              'batches_per_s': round(batches / wall, 1),
              'cores': {r: round(s / wall, 4) for r, s in cpu.items()},
              'cpu_ms_per_batch': {r: round(1e3 * s / max(batches, 1), 4)
                                   for r, s in cpu.items()}}
    print(f'  {label}: {record["batches_per_s"]} batches/s; live {record["cores"]["live"]:.3f} '
          f'of a core ({record["cpu_ms_per_batch"]["live"]:.3f} ms per batch), recorder '
          f'{record["cores"]["recorder"]:.3f} ({record["cpu_ms_per_batch"]["recorder"]:.3f} '
          f'ms)', flush=True)
    return record


def main():
    """Run the suite with the live view, measure the two windows, write the results."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--window', type=float, default=WINDOW_S, help='seconds per window')
    args = parser.parse_args()
    os.environ['ROS_DOMAIN_ID'] = DOMAIN_ID
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    print('\n'.join(_common.machine()))
    _common.header('(v) the live view at the rate of the suite, beside the recorder')
    port = free_port()
    with tempfile.TemporaryDirectory(prefix='nv-bench-live-') as workdir:
        log_path = Path(workdir) / 'suite.log'
        with open(log_path, 'w') as log:
            suite = subprocess.Popen(
                [sys.executable, '-m', 'nv_bringup.supervisor', '--live', '--live-port',
                 str(port), '--record', str(Path(workdir) / 'rec')], stdout=log,
                stderr=subprocess.STDOUT, start_new_session=True)
        client = None
        try:
            deadline = time.monotonic() + 120.0
            while 'start gate open' not in log_path.read_text() or \
                    'serving /nv/counts' not in log_path.read_text():
                if time.monotonic() > deadline or suite.poll() is not None:
                    raise RuntimeError(f'the suite did not start:\n{log_path.read_text()}')
                time.sleep(0.1)
            pids = {name.split('/')[1]: int(pid) for name, pid in re.findall(
                r'^\[supervisor\] started (\S+) \(pid (\d+)\)', log_path.read_text(),
                re.MULTILINE)}
            # The batches: a client subscribed to /nv/counts only, through both windows.
            counter = FoxgloveClient(f'ws://127.0.0.1:{port}', topics=['/nv/counts'])
            time.sleep(WARMUP_S)

            def batches():
                return counter.count('/nv/counts')

            idle = describe('counts-only client', *window(pids, args.window, batches))
            client = FoxgloveClient(f'ws://127.0.0.1:{port}')
            client.wait_until(lambda: len(client.advertised()) >= 8 and all(
                client.count(t) for t in ('/nv/estimate', '/nv/counts', '/nv/fisher')),
                30.0, 'every channel flowing')
            before = {t: client.count(t) for t in client.advertised()}
            full = describe('a client on every channel', *window(pids, args.window, batches))
            received = {t: client.count(t) - before.get(t, 0) for t in client.advertised()}
            print(f'  received per topic in that window: {received}', flush=True)
            healed = len(re.findall(r'advertised \S+ again', log_path.read_text()))
        finally:
            for c in (client, locals().get('counter')):
                if c is not None:
                    c.close()
            suite.send_signal(signal.SIGINT)
            suite.wait(timeout=120)
    results = {'warmup_s': WARMUP_S, 'window_s': args.window, 'counts_only': idle,
               'every_channel': full, 'received_per_topic': received,
               'advertised_again': healed, 'exit_code': suite.returncode}
    _common.write_json('bench_live', results)
    share = full['cores']['live']
    print(f'  live view with a client on every channel: {share:.3f} of a core '
          f'({"<" if share < 0.10 else ">="} 0.10, the aim); the recorder '
          f'{full["cores"]["recorder"]:.3f}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
