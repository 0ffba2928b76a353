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
(r) The demo's holds over several backend seeds: eta_T measured / model in every hold.

``nv-demo`` (the scenario of ``make demo``: real processes, recorded, the replay's check) run
once per seed of ``--seeds`` (default 11, the package default, then 1, 2, 3, 4), each with a
copy of the package's ``config/demo.yaml`` whose ``nv_sim_backend`` ``seed`` is changed and
nothing else. From each run's ``report/demo_check.json``: the coverage of the truth by the
95 % intervals and, per hold of the trajectory, eta_T measured from the posterior variance
over eta_T of the model (the sensitivity the programs run should give). The aim (issue 19):
every hold within ``--tolerance`` (0.10) of the model in every run, the hold after the
step included (before issue 19 it read 1.275, 2.26, 3.48 and 8.87 in some runs: a remnant
alias mode kept through the relocalisation).

Needs ``source scripts/env.sh``. Not in ``run_all.py``: ~1.5 min per seed on the 2-core
machine, run alone (the demo is real time at its ``time_scale``). Results go to
``bench/results/bench_demo_holds.json`` (``--out``).
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import argparse  # noqa: I100, I202
import json
from pathlib import Path
import subprocess
import sys
import tempfile

from ament_index_python.packages import get_package_share_directory
import yaml


def build_parser():
    """Return the argument parser of the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, nargs='+', default=[11, 1, 2, 3, 4],
                        help="the backend's seeds (11 1 2 3 4)")
    parser.add_argument('--tolerance', type=float, default=0.10,
                        help='largest |eta measured / model - 1| of a hold (0.10)')
    parser.add_argument('--out', default=None, help='JSON results path')
    return parser


def run_seed(seed, work):
    """Run the demo with the backend's ``seed``; return its check (demo_check.json)."""
    config = Path(get_package_share_directory('nv_bringup')) / 'config' / 'demo.yaml'
    params = yaml.safe_load(config.read_text(encoding='utf-8'))
    backends = [key for key in params if key.endswith('nv_sim_backend')]
    if len(backends) != 1:
        raise RuntimeError(f'{config}: expected one nv_sim_backend section, got {backends}')
    params[backends[0]]['ros__parameters']['seed'] = seed
    path = work / f'demo_seed{seed}.yaml'
    path.write_text(yaml.safe_dump(params, sort_keys=False), encoding='utf-8')
    out = work / f'seed{seed}'
    done = subprocess.run(['nv-demo', '--params-file', str(path), '--out', str(out),
                           '--quiet'], capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        raise RuntimeError(f'nv-demo (seed {seed}) exited {done.returncode}: '
                           f'{done.stderr.strip()[-2000:]}')
    return json.loads((out / 'report' / 'demo_check.json').read_text(encoding='utf-8'))


def main(argv=None):
    """Run the demo per seed, print the holds and write the JSON."""
    args = build_parser().parse_args(argv)
    if not args.seeds or not args.tolerance > 0.0:
        print('error: expected --seeds and --tolerance > 0', file=sys.stderr)
        return 2
    _common.header(f'(r) nv-demo holds over the backend seeds {args.seeds}')
    work = Path(tempfile.mkdtemp(prefix='nv-demo-holds-'))
    runs, worst = [], 0.0
    for seed in args.seeds:
        check = run_seed(seed, work)
        ratios = [w['eta_ratio'] for w in check['holds']]
        known = [r for r in ratios if r is not None]
        off = max((abs(r - 1.0) for r in known), default=float('inf'))
        worst = max(worst, off if len(known) == len(ratios) else float('inf'))
        runs.append({'seed': seed, 'coverage': check['coverage'], 'eta_ratios': ratios,
                     'holds': check['holds']})
        print(f'seed {seed:3d}: coverage {check["coverage"]}, eta_T measured / model per '
              f'hold {[r and round(r, 3) for r in ratios]}', flush=True)
    met = worst <= args.tolerance
    print(f'largest |eta measured / model - 1| over {len(runs)} runs: {worst:.3f} '
          f"({'within' if met else 'BEYOND'} {args.tolerance:g}); work directory {work}")
    _common.write_json('bench_demo_holds', {'arguments': vars(args), 'runs': runs,
                                            'worst': worst, 'met': met}, path=args.out)
    return 0 if met else 1


if __name__ == '__main__':
    sys.exit(main())
