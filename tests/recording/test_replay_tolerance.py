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
``nv-replay`` on what the wire and a killed recorder leave: bad messages, unfinished files.

A recording of the run of ``conftest.write_bag`` with junk added by "another node" (malformed
programs of ten kinds that are valid CDR, programs whose bytes do not decode, a message of
another type on the estimate topic, a topic the replay does not know) is analysed like the
clean one: every command succeeds, lists the invalid messages, and the re-estimation equals
the clean recording's. An unfinished recording (the file cut inside its data, no summary, or
an empty last split) is read up to its last complete chunk with a warning naming ``repair``,
and ``repair`` then gives the same analysis. ``--strict`` turns either into exit code 3.
"""

import csv
import json
import shutil

from mcap.reader import make_reader
from nv_core import library
from nv_recording import bag
from nv_recording import replay
from nv_recording.bag.recovery import read_unfinished
from nv_recording.replay.reader import Bag
import pytest

PROGRAM = library.build_program('ramsey', interrogation_time_s=1e-6, shots=2000,
                                operating_temperature_k=305.0)


def run(capsys, *argv):
    code = replay.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _set(field, value):
    def change(msg):
        msg[field] = value
    return change


#: Ten kinds of malformed program, each valid CDR (another node can publish them).
MALFORMED = {
    'alpha_rad empty': _set('alpha_rad', []),
    'beta_rad too long': _set('beta_rad', [0.1] * 7),
    'gamma_rad not finite': _set('gamma_rad', [float('nan'), 0.0]),
    'unknown protocol': _set('protocol', 'bogus'),
    'negative tau': _set('tau_s', -1e-6),
    'no shots': _set('shots', 0),
    'drive frequency not finite': _set('mw_frequency_hz', float('inf')),
    'negative initialisation': _set('t_init_s', -1.0),
    'pulse length not finite': _set('t_p_s', float('nan')),
    'negative temperature': _set('operating_temperature_k', -5.0),
}
#: Each kind this many times: 50 malformed programs.
REPEATS = 5


def _junk(writing, share_prefix, path):
    """Write ``path``: the junk of the module docstring; return {kind: messages}."""
    header, types = writing.header, writing.TYPES
    out = writing.BagWriter(path, share_prefix)
    stamp = writing.START_NS + 10 ** 6
    for repeat in range(REPEATS):
        for index, (kind, change) in enumerate(MALFORMED.items()):
            msg = writing.program_msg(PROGRAM, f'intruder/{kind}', stamp)
            change(msg)
            stamp += 1000
            out.write('/nv/program', types['program'], msg, stamp)
    # Bytes that are no PulseProgram at all (a CDR stream cut short, garbage).
    channel = out._channel('/nv/program', types['program'])
    for data in (b'\x00\x01\x00\x00\x07', b'garbage' * 3):
        stamp += 1000
        out._writer.add_message(channel, log_time=stamp, data=data, publish_time=stamp,
                                sequence=0)
    # Another type on the estimate topic, and a topic nobody analyses.
    out.write('/nv/estimate', 'sensor_msgs/msg/Temperature',
              {'header': header(stamp), 'temperature': 31.0, 'variance': 0.0}, stamp + 1)
    out.write('/nv/elsewhere', 'sensor_msgs/msg/Temperature',
              {'header': header(stamp), 'temperature': 1.0, 'variance': 0.0}, stamp + 2)
    out.finish()
    return {'malformed': REPEATS * len(MALFORMED), 'undecodable': 2, 'wrong type': 1}


@pytest.fixture
def with_junk(tmp_path, recorded, share_prefix, writing):
    """Return the recorded run with a second split file of junk (the run, then the junk)."""
    path = tmp_path / 'junk'
    shutil.copytree(recorded.path, path)
    first = bag.mcap_paths(path)[0]
    junk = path / bag.split_file_name(path, 1)
    kinds = _junk(writing, share_prefix, junk)
    bag.write_metadata_from_files(path, [first, junk])
    return path, kinds


def test_every_command_analyses_a_recording_with_invalid_messages(
        capsys, recorded, with_junk, tmp_path, writing):
    path, kinds = with_junk
    expected = sum(kinds.values())                      # 50 + 2 + 1
    code, out, err = run(capsys, 'info', path, '--quiet')
    assert code == 0, err
    info = json.loads(out)
    invalid = info['invalid_messages']
    assert invalid['count'] == expected, invalid['listed']
    assert invalid['per_topic'] == {'/nv/program': 52, '/nv/estimate': 1}
    reasons = [row['reason'] for row in invalid['listed']]
    assert sum('does not convert' in r for r in reasons) == 50
    assert sum('does not decode' in r for r in reasons) == 2
    assert sum('expected nv_msgs_py/msg/TemperatureEstimate' in r for r in reasons) == 1
    named = {row['reason'].split(':', 2)[1].strip() for row in invalid['listed']
             if 'does not convert' in row['reason']}
    assert len(named) >= 8, named                      # the failing fields are named
    assert all(row['log_time_ns'] > writing.START_NS for row in invalid['listed'])
    assert info['topics_not_analysed'] == ['/nv/elsewhere']
    assert info['batches'] == len(recorded.batches)
    assert f'{expected} invalid messages not analysed' in err

    clean = json.loads(run(capsys, 'estimate', recorded.path, '--quiet')[1])
    code, out, err = run(capsys, 'estimate', path, '--quiet')
    assert code == 0, err
    dirty = json.loads(out)
    assert dirty['final'] == clean['final'] and dirty['comparison'] == clean['comparison']
    assert dirty['invalid_messages']['count'] == expected

    code, out, err = run(capsys, 'export', path, '--out', tmp_path / 'csv', '--quiet')
    assert code == 0, err
    with open(tmp_path / 'csv' / 'invalid_messages.csv', newline='') as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == expected and set(rows[0]) == {'log_time_ns', 'topic', 'type', 'reason'}
    assert json.loads(out)['rows']['invalid_messages.csv'] == expected

    code, out, err = run(capsys, 'report', path, '--out', tmp_path / 'report', '--quiet')
    assert code == 0, err
    summary = (tmp_path / 'report' / 'summary.md').read_text()
    assert f'{expected} invalid messages' in summary and 'alpha_rad' in summary
    assert json.loads((tmp_path / 'report' / 'summary.json').read_text())[
        'invalid_messages']['count'] == expected

    # Asked to be strict: the same output, then exit code 3 and one error line.
    code, out, err = run(capsys, 'info', path, '--quiet', '--strict')
    assert code == 3 and json.loads(out)['invalid_messages']['count'] == expected
    assert err.splitlines()[-1] == (f'error: done with {expected} invalid messages and 0 files '
                                    'not read whole (--strict)')


def test_a_clean_recording_has_no_invalid_message_and_strict_passes(capsys, recorded, tmp_path):
    code, out, err = run(capsys, 'info', recorded.path, '--quiet', '--strict')
    assert code == 0 and err == ''
    info = json.loads(out)
    assert info['invalid_messages'] == {'count': 0, 'per_topic': {}, 'listed': []}
    assert info['warnings'] == [] and info['topics_not_analysed'] == []
    code, _, _ = run(capsys, 'export', recorded.path, '--out', tmp_path / 'csv', '--quiet')
    assert code == 0
    assert (tmp_path / 'csv' / 'invalid_messages.csv').read_text().strip() == (
        'log_time_ns,topic,type,reason')


def _killed(recorded_copy, keep_metadata):
    """Cut the recording's file inside its second chunk (a SIGKILLed recorder)."""
    path = recorded_copy.path
    mcap_file = bag.mcap_paths(path)[0]
    with open(mcap_file, 'rb') as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    cut = chunks[1].chunk_start_offset + chunks[1].chunk_length // 2
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[:cut])
    if not keep_metadata:
        (path / bag.METADATA_FILE).unlink()
    return path, mcap_file


def _log_times(mcap_file):
    with open(mcap_file, 'rb') as fh:
        return [m.log_time for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]


@pytest.mark.parametrize('keep_metadata', [False, True], ids=['no-metadata', 'metadata'])
def test_a_killed_recording_is_read_up_to_its_last_complete_chunk(capsys, recorded_copy,
                                                                  tmp_path, keep_metadata):
    original = _log_times(bag.mcap_paths(recorded_copy.path)[0])
    path, mcap_file = _killed(recorded_copy, keep_metadata)
    # What the complete chunks hold, by the repair tool's reader (mcap's stream reader).
    complete = [m.log_time for m in read_unfinished(mcap_file)['messages']]
    assert 0 < len(complete) < len(original) and complete == original[:len(complete)]
    results = {}
    for verb, extra in (('info', []), ('estimate', []),
                        ('export', ['--out', tmp_path / 'csv']),
                        ('report', ['--out', tmp_path / 'report'])):
        code, out, err = run(capsys, verb, path, '--quiet', *extra)
        assert code == 0, (verb, err)
        results[verb] = json.loads(out)
        assert f'nv-replay repair {path}' in err and 'unfinished' in err, err
        assert any('messages read, up to its last complete chunk' in w
                   for w in results[verb]['warnings'])
    info = results['info']
    # Every message of every complete chunk, in file order, and nothing else.
    assert info['messages'] == len(complete)
    assert 0 < info['batches'] < len(recorded_copy.batches)
    with open(tmp_path / 'csv' / 'counts.csv', newline='') as fh:
        seqs = [int(row['batch_seq']) for row in csv.DictReader(fh)]
    assert seqs == [b['batch_seq'] for b in recorded_copy.batches[:len(seqs)]]
    code, _, err = run(capsys, 'info', path, '--quiet', '--strict')
    assert code == 3 and 'files not read whole' in err

    # repair completes the file; the analysis is then the same, without the warning.
    code, out, err = run(capsys, 'repair', path, '--quiet')
    assert code == 0, err
    code, out, err = run(capsys, 'info', path, '--quiet', '--strict')
    assert code == 0 and err == ''
    repaired = json.loads(out)
    for key in ('messages', 'batches', 'topics', 'programs', 'lab_time_s'):
        assert repaired[key] == info[key], key
    estimate = json.loads(run(capsys, 'estimate', path, '--quiet')[1])
    assert estimate['final'] == results['estimate']['final']


def test_an_empty_last_split_is_skipped_with_a_warning(capsys, recorded_copy):
    path = recorded_copy.path
    (path / bag.METADATA_FILE).unlink()
    empty = path / bag.split_file_name(path, 1)
    empty.write_bytes(b'')                       # opened, nothing flushed, then SIGKILL
    code, out, err = run(capsys, 'info', path, '--quiet')
    assert code == 0, err
    info = json.loads(out)
    assert info['batches'] == len(recorded_copy.batches)
    assert [w for w in info['warnings'] if 'empty' in w and 'skipped' in w]
    assert 'nv-replay repair' in err
    assert run(capsys, 'info', path, '--quiet', '--strict')[0] == 3


def test_split_files_without_metadata_are_read_in_split_order(tmp_path, recorded):
    # _10 after _2 (the split index), not by name.
    path = tmp_path / 'lab4'
    path.mkdir()
    source = bag.mcap_paths(recorded.path)[0]
    for index in (10, 2, 1, 0):
        shutil.copy(source, path / f'lab4_{index}.mcap')
    assert [p.name for p in Bag(str(path)).files] == [
        'lab4_0.mcap', 'lab4_1.mcap', 'lab4_2.mcap', 'lab4_10.mcap']


def test_a_file_that_is_not_mcap_is_still_a_bad_input(capsys, recorded_copy):
    mcap_file = bag.mcap_paths(recorded_copy.path)[0]
    mcap_file.write_bytes(b'not an mcap file\n' * 10)
    code, out, err = run(capsys, 'info', recorded_copy.path)
    assert code == 2 and out == '' and 'not an MCAP file' in err
