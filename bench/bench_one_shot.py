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
(m2) Programs of one-shot publishers in the recording: how many, and how long discovery takes.

Needs the built workspace (``source scripts/env.sh``); not part of ``run_all.py``. DDS domain
126 (``NV_BENCH_DOMAIN``), localhost discovery. A sequencer (open loop: its latched program,
as in a run) and a recorder (``discovery_period_s`` 0.1) run; then ``PUBLISHERS`` one-shot
publisher processes, ``PARALLEL`` at a time, each a new participant as ``ros2 topic pub
--once`` is: it creates a transient-local ``/nv/program`` publisher (``PROGRAM_QOS``),
publishes one valid program at once (``now``) or once the recorder is matched (``wait``, as
``ros2 topic pub --once -w``), lives ``LIFE_S`` after publishing and exits; it reports how long
its publisher took to match the recorder (or that it never did while it lived). The recorder
is then stopped and the programs in its bag counted. Results go to
``bench/results/bench_one_shot.json``.
"""

import _common
from _ros import executable_path

import concurrent.futures  # noqa: I100, I202
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nv_recording import bag

DOMAIN_ID = os.environ.get('NV_BENCH_DOMAIN', '126')
PUBLISHERS = 100
PARALLEL = 4
LIFE_S = 1.0
#: The child: one publisher, one program, then LIFE_S; prints its match latency as JSON.
CHILD = r"""
import json, sys, time
import rclpy
from nv_bridge.qos import PROGRAM_QOS
from nv_bridge.to_msg import program_to_msg
from nv_core import library
from nv_msgs_py.msg import PulseProgram as PulseProgramMsg
index, mode, life = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
rclpy.init()
node = rclpy.create_node(f'one_shot_{index}', namespace='nv')
publisher = node.create_publisher(PulseProgramMsg, '/nv/program', PROGRAM_QOS)
program = library.build_program('ramsey', interrogation_time_s=1e-6, shots=1000,
                                operating_temperature_k=305.0)
created = time.monotonic()
if mode == 'wait':
    while publisher.get_subscription_count() < 1 and time.monotonic() - created < 10.0:
        time.sleep(0.002)
publisher.publish(program_to_msg(program, program_id=f'one_shot/{index}'))
matched = None
end = time.monotonic() + life
while time.monotonic() < end:
    if matched is None and publisher.get_subscription_count() >= 1:
        matched = time.monotonic() - created
    time.sleep(0.002)
print(json.dumps({'index': index, 'matched_after_s': matched}))
node.destroy_node()
rclpy.try_shutdown()
"""


def one_shot(index, mode):
    """Run one one-shot publisher process; return its report."""
    done = subprocess.run([sys.executable, '-c', CHILD, str(index), mode, str(LIFE_S)],
                          capture_output=True, text=True, timeout=60, env=dict(os.environ))
    lines = [line for line in done.stdout.splitlines() if line.startswith('{')]
    return json.loads(lines[-1]) if lines else {'index': index, 'matched_after_s': None,
                                                'error': done.stderr[-300:]}


def recorded_programs(bag_dir):
    """Return the program ids of the bag's ``/nv/program`` channel."""
    ids = []
    for path in bag.mcap_paths(bag_dir):
        with open(path, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, _, _, decoded in reader.iter_decoded_messages(topics=['/nv/program']):
                ids.append(decoded.program_id)
    return ids


def run_mode(mode, workdir, log):
    """Run the publishers of one mode; return its record."""
    output = Path(workdir) / f'bag_{mode}'
    sequencer = subprocess.Popen([executable_path('nv_sequencer', 'nv-sequencer'), '--ros-args',
                                  '-p', 'closed_loop:=false'], stdout=log,
                                 stderr=subprocess.STDOUT, start_new_session=True)
    recorder = subprocess.Popen([executable_path('nv_recording', 'nv-recorder'), '--ros-args',
                                 '-p', f'output:={output}', '-p', 'discovery_period_s:=0.1'],
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        time.sleep(5.0)                  # both up, the recorder subscribed to /nv/program
        with concurrent.futures.ThreadPoolExecutor(PARALLEL) as pool:
            reports = list(pool.map(lambda i: one_shot(i, mode), range(PUBLISHERS)))
    finally:
        for process in (sequencer, recorder):
            process.send_signal(signal.SIGINT)
            process.wait(timeout=60)
    ids = recorded_programs(output)
    recorded = sorted(int(p.split('/')[1]) for p in ids if p.startswith('one_shot/'))
    latencies = sorted(r['matched_after_s'] for r in reports
                       if r.get('matched_after_s') is not None)
    unmatched = sum(r.get('matched_after_s') is None for r in reports)
    record = {'mode': mode, 'publishers': PUBLISHERS, 'life_s': LIFE_S,
              'recorded': len(recorded), 'unmatched_while_alive': unmatched,
              'match_latency_s': {q: latencies[int(q * (len(latencies) - 1))]
                                  for q in (0.5, 0.9, 0.99)} if latencies else None,
              'match_latency_max_s': latencies[-1] if latencies else None}
    print(f'  {mode}: {len(recorded)} of {PUBLISHERS} programs recorded; match latency p50 '
          f'{record["match_latency_s"] and record["match_latency_s"][0.5]} s, max '
          f'{record["match_latency_max_s"]} s, {unmatched} not matched while alive',
          flush=True)
    return record


def main():
    """Run both modes; write the results."""
    os.environ['ROS_DOMAIN_ID'] = DOMAIN_ID
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    print('\n'.join(_common.machine()))
    _common.header(f'(m2) {PUBLISHERS} one-shot publishers, each living {LIFE_S:g} s')
    with tempfile.TemporaryDirectory(prefix='nv-bench-one-shot-') as workdir:
        with open(Path(workdir) / 'children.log', 'w') as log:
            records = [run_mode(mode, workdir, log) for mode in ('now', 'wait')]
    _common.write_json('bench_one_shot', {'runs': records})
    return 0


if __name__ == '__main__':
    sys.exit(main())
