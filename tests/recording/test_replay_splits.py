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
``nv-replay`` on a bag of many split files: the files are read in split order.

The recording of tests/recording/conftest.py is cut into :data:`SPLITS` MCAP files
``<name>_0.mcap`` ... ``<name>_11.mcap`` (consecutive runs of its messages, in file order),
with no ``metadata.yaml``: split ``_2`` must be read before ``_10``, as
:func:`nv_recording.bag.mcap_paths` orders them, not by file name.
"""

import json

from nv_recording import bag
from nv_recording import replay
import pytest

#: Number of split files (more than 10, so that name order and split order differ).
SPLITS = 12


def split_bag(source_dir, bag_dir):
    """Write the messages of bag ``source_dir`` as :data:`SPLITS` split files in ``bag_dir``."""
    content = bag.read_unfinished(bag.mcap_path(source_dir))
    messages = content['messages']
    size = -(-len(messages) // SPLITS)
    bag_dir.mkdir()
    for index in range(SPLITS):
        part = dict(content, messages=messages[index * size:(index + 1) * size],
                    metadata=content['metadata'] if index == 0 else [])
        assert part['messages']
        bag.rewrite_mcap(part, bag_dir / bag.split_file_name(bag_dir, index))
    assert not (bag_dir / bag.METADATA_FILE).exists()
    return bag_dir


@pytest.fixture(scope='module')
def split_recording(tmp_path_factory, recorded):
    """Return the path of the recorded run cut into :data:`SPLITS` files, no metadata.yaml."""
    return split_bag(recorded.path, tmp_path_factory.mktemp('splits') / 'split')


def run_json(capsys, *argv):
    code = replay.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


def test_the_split_files_are_taken_in_split_order(split_recording):
    files = replay.Bag(str(split_recording)).files
    assert [f.name for f in files] == [f'split_{i}.mcap' for i in range(SPLITS)]
    assert files == bag.mcap_paths(split_recording)


def test_info_reads_the_split_files_in_split_order(capsys, recorded, split_recording):
    info = run_json(capsys, 'info', split_recording, '--quiet')
    assert [name.rsplit('/', 1)[1] for name in info['files']] == [
        f'split_{i}.mcap' for i in range(SPLITS)]
    assert {name: t['count'] for name, t in info['topics'].items()} == recorded.counts
    assert info['batches'] == len(recorded.batches)
    assert [c['program_id'] for c in info['program_changes']] == ['target/1']
    assert info['run']['parameters']['/nv/nv_estimator'] == recorded.estimator


def test_estimate_over_the_split_files_is_that_of_the_whole_recording(capsys, recorded,
                                                                      split_recording):
    # Read out of order, the batches would reach the filter out of order: other estimates,
    # and the stream tracker would count gaps and restarts that are not in the recording.
    result = run_json(capsys, 'estimate', split_recording, '--quiet')
    assert result['settings'] == recorded.estimator
    assert result['batches_used'] == len(recorded.batches)
    assert (result['gaps'], result['lost_batches'], result['backend_restarts']) == (1, 1, 0)
    comparison = result['comparison']
    assert comparison['matched'] == comparison['recorded'] == len(recorded.estimates)
    assert comparison['unmatched_replayed'] == 0
    for name in replay.COMPARED_FIELDS:
        assert comparison[f'max_abs_diff_{name}'] <= 1e-12, name
