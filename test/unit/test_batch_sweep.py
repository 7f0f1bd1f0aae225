"""The batch_sweep command in process, and the physics it shows."""
import io
import json
import math
import os
import sys

import numpy as np
import pytest

from gear_rig_sim.cli.batch_sweep import main
from gear_rig_sim.sweep.summary import summarize
from gear_rig_sim.sweep.results import CSV_COLUMNS, read_csv, write_csv
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep

REQUIRED_COLUMNS = (
    'direction', 'mesh_frequency_hz', 'odte_m', 'dte_rms_m', 'dte_mean_m', 'dte_min_m',
    'dte_max_m', 'backside_contact_fraction', 'separation_fraction',
    'clutch_in_disengaged_fraction', 'clutch_out_disengaged_fraction')

# a tiny grid: 2400 and 2520 Hz, up then down, 3000 steps a point
TINY = ['--f-start', '2400', '--f-stop', '2600', '--ratio', '1.05',
        '--settle-steps', '2000', '--average-steps', '1000']
TINY_SPEC = dict(f_start=2400.0, f_stop=2600.0, ratio=1.05, settle_steps=2000, average_steps=1000)


NC_SWEEP = ['--f-start', '2000', '--f-stop', '3200', '--ratio', '1.02',
            '--settle-steps', '20000', '--average-steps', '5000']
LINEAR_NC_HZ = 2700.0       # the paper's "around 2700 Hz"; test_model_physics checks it to 2 %


def header(path):
    with open(path) as fh:
        return fh.readline().strip().split(',')


def assert_rows_equal(got, expected):
    """Exactly equal, column by column: the command runs the same kernel on the same spec."""
    assert len(got) == len(expected)
    for i, (g, e) in enumerate(zip(got, expected)):
        for k in CSV_COLUMNS:
            assert g[k] == e[k], (i, k, g[k], e[k])


def test_csv_round_trip_is_exact_with_numpy_floats_and_a_fault_row(tmp_path):
    rows = run_sweep(SweepSpec({}, direction='up', **TINY_SPEC))
    assert isinstance(rows[0]['mesh_frequency_hz'], np.floating)     # from the numpy grid
    fault = dict(rows[-1], point=2, status='fault: DTE beyond fault_dte_limit at step 9')
    fault.update({k: float('nan') for k in CSV_COLUMNS if k not in
                  ('direction', 'point', 'mesh_frequency_hz', 'shaft_speed_rpm', 'status')})
    write_csv(rows + [fault], tmp_path / 'x.csv')
    back = read_csv(tmp_path / 'x.csv')
    assert_rows_equal(back[:-1], rows)
    assert back[-1]['status'] == fault['status'] and math.isnan(back[-1]['odte_m'])


def test_sweep_writes_csv_and_summary_equal_to_run_sweep(tmp_path, capsys):
    out = tmp_path / 'cb.csv'
    rc = main(TINY + ['--clutch-config', 'CB', '--excitation', 'driver', '--amplitude', '5e-6',
                      '--set', 'clutch_damping_ratio=0.05', '--out', str(out)])
    assert rc == 0
    assert set(REQUIRED_COLUMNS) <= set(header(out))
    rows = read_csv(out)
    assert [(r['direction'], r['mesh_frequency_hz']) for r in rows] == [
        ('up', 2400.0), ('up', 2520.0), ('down', 2520.0), ('down', 2400.0)]
    values = dict(clutch_config='CB', excitation='driver', excitation_amplitude=5e-6,
                  clutch_damping_ratio=0.05)
    expected = run_sweep(SweepSpec(values, direction='updown', **TINY_SPEC))
    assert_rows_equal(rows, expected)
    summary = json.loads(out.with_suffix('.json').read_text())
    for k, v in summarize(expected).items():
        assert summary[k] == v, k
    assert summary['inputs']['overrides'] == values
    assert summary['inputs']['model_values']['clutch_config'] == 'CB'
    assert summary['inputs']['sweep'] == dict(TINY_SPEC, direction='updown', planned_points=4)
    err = capsys.readouterr().err
    assert str(out) in err and '\r' not in err          # no progress line off a terminal


def test_default_output_is_batch_sweep_csv_in_the_working_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(TINY + ['--direction', 'down']) == 0
    assert sorted(os.listdir(tmp_path)) == ['batch_sweep.csv', 'batch_sweep.json',
                                            'batch_sweep_spectra.npz']
    assert [r['direction'] for r in read_csv(tmp_path / 'batch_sweep.csv')] == ['down', 'down']
    assert 'batch_sweep.csv' in capsys.readouterr().err


@pytest.mark.parametrize('args,name', [
    (['--set', 'backlash=-1'], 'backlash'),
    (['--clutch-config', 'XX'], 'clutch_config'),
    (['--excitation', 'shaft'], 'excitation'),
    (['--f-start', '3000', '--f-stop', '2000'], 'f_start'),
    (['--ratio', '0.9'], 'ratio'),
    (['--direction', 'sideways'], 'direction'),
    (['--dt', '1e-3'], 'dt'),                           # unstable for the stiffest mode
    (['--settle-steps', 'many'], 'settle_steps'),
    (['--set', 'no_such_parameter=1'], 'no_such_parameter'),
    (['--set', 'steps_per_tick=10'], 'steps_per_tick'),  # a sim_node setting, not the model's
    (['--set', 'mesh_frequency=2000'], 'mesh_frequency'),  # the grid sets it
    (['--case', 'a:clutch_config=CB', '--case', 'b:gear1_inertia=0'], 'gear1_inertia'),
    (['--case', 'a:clutch_config=CB', '--case', 'a:clutch_config=CI'], 'case'),
    (['--jobs', '0'], 'jobs'),
])
def test_bad_input_names_the_parameter_exits_2_and_writes_nothing(tmp_path, capsys, args, name):
    assert main(TINY + args + ['--out', str(tmp_path / 'x.csv')]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f'batch_sweep: error: {name}: '), err
    assert len(err.strip().splitlines()) == 1
    assert os.listdir(tmp_path) == []


def test_unknown_option_exits_2(tmp_path, capsys):
    assert main(['--no-such-option', '--out', str(tmp_path / 'x.csv')]) == 2
    assert 'batch_sweep: error:' in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


@pytest.mark.slow
def test_cases_run_in_parallel_and_each_equals_its_serial_run(tmp_path):
    out = tmp_path / 'study.csv'
    rc = main(TINY + ['--case', 'nc:clutch_config=NC',
                      '--case', 'cb:clutch_config=CB,excitation=driver,direction=up',
                      '--jobs', '2', '--out', str(out)])
    assert rc == 0
    assert sorted(os.listdir(tmp_path)) == ['study_cb.csv', 'study_cb.json',
                                            'study_cb_spectra.npz', 'study_nc.csv',
                                            'study_nc.json', 'study_nc_spectra.npz']
    assert_rows_equal(read_csv(tmp_path / 'study_nc.csv'),
                      run_sweep(SweepSpec(dict(clutch_config='NC'), **TINY_SPEC)))
    assert_rows_equal(read_csv(tmp_path / 'study_cb.csv'),
                      run_sweep(SweepSpec(dict(clutch_config='CB', excitation='driver'),
                                          **dict(TINY_SPEC, direction='up'))))
    summary = json.loads((tmp_path / 'study_cb.json').read_text())
    assert summary['inputs']['case'] == 'cb' and summary['inputs']['sweep']['direction'] == 'up'


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_shows_point_frequency_and_odte_on_a_terminal(tmp_path, monkeypatch):
    term = _Terminal()
    monkeypatch.setattr(sys, 'stderr', term)
    assert main(TINY + ['--out', str(tmp_path / 'p.csv')]) == 0
    text = term.getvalue()
    assert 'point 1/4' in text and 'point 4/4' in text
    assert '2520.0 Hz' in text and 'ODTE ' in text


@pytest.fixture(scope='module')
def nc_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp('nc') / 'nc.csv'
    assert main(NC_SWEEP + ['--direction', 'updown', '--out', str(out)]) == 0
    return read_csv(out), json.loads(out.with_suffix('.json').read_text())


def test_nc_sweep_jumps_onto_a_softening_branch_with_contact_loss(nc_sweep):
    rows, summary = nc_sweep
    assert summary['faults'] == []
    up = {round(r['mesh_frequency_hz'], 6): r for r in rows if r['direction'] == 'up'}
    down = {round(r['mesh_frequency_hz'], 6): r for r in rows if r['direction'] == 'down'}
    # the increasing sweep jumps up: the lower branch ends and the response lands on the upper one
    jumps_up = summary['jumps']['up']
    assert jumps_up and all(j['kind'] == 'up' for j in jumps_up)
    assert max(j['ratio'] for j in jumps_up) > 2.0
    # the two sweeps disagree over a band: two stable responses at one speed
    band = summary['multivalued_band_hz']
    assert band is not None
    lo, hi = band
    # softening: the band lies below the linear natural frequency (the peak bends to the left),
    # and the increasing sweep's jump is where the band ends
    assert hi < LINEAR_NC_HZ
    assert any(j['from_hz'] == hi for j in jumps_up)
    in_band = [f for f in up if lo <= f <= hi]
    assert len(in_band) >= 3
    for f in in_band:
        # the decreasing sweep stays on the upper branch, where the teeth lose contact ...
        assert down[f]['odte_m'] > 1.5 * up[f]['odte_m']
        assert down[f]['separation_fraction'] > 0.2
        assert up[f]['separation_fraction'] < down[f]['separation_fraction']
    # ... and the lower branch there is (nearly) always in contact
    assert up[min(in_band)]['separation_fraction'] == 0.0
    # above the band the response is single-valued: both sweeps give the same ODTE
    for f in up:
        if f > hi * 1.02 + 1e-6:
            assert down[f]['odte_m'] == pytest.approx(up[f]['odte_m'], rel=0.02), f
    # backlash 400 um is far larger than the vibration: no back-side contact anywhere
    assert all(r['backside_contact_fraction'] == 0.0 for r in rows)


def test_numerical_fault_ends_the_sweep_writes_rows_so_far_and_exits_1(nc_sweep, tmp_path, capsys):
    rows, summary = nc_sweep
    up = [r for r in rows if r['direction'] == 'up']
    jump = next(i for i, r in enumerate(up)
                if r['mesh_frequency_hz'] > summary['multivalued_band_hz'][1])
    # a DTE limit that the lower branch stays inside and the upper branch exceeds
    below = max(r['dte_max_m'] for r in up[:jump])
    assert up[jump]['dte_max_m'] > below * 1.01
    limit = 0.5 * (below + up[jump]['dte_max_m'])
    out = tmp_path / 'fault.csv'
    assert main(NC_SWEEP + ['--direction', 'up', '--set', f'fault_dte_limit={limit!r}',
                            '--out', str(out)]) == 1
    got = read_csv(out)
    assert len(got) == jump + 1
    assert_rows_equal(got[:jump], up[:jump])
    assert got[-1]['status'].startswith('fault: DTE beyond fault_dte_limit')
    assert math.isnan(got[-1]['odte_m'])
    assert json.loads(out.with_suffix('.json').read_text())['faults'] == [got[-1]['status']]
    assert 'numerical fault' in capsys.readouterr().err


def test_separate_multivalued_bands_are_not_merged():
    from gear_rig_sim.sweep.summary import multivalued_bands, summarize
    rows = []
    odte_up = [1, 1, 1, 1, 1, 1]
    odte_down = [3, 1, 1, 3, 3, 1]          # differs at 100 Hz and at 400-500 Hz
    for d, vals in (('up', odte_up), ('down', odte_down)):
        for f, v in zip((100, 200, 300, 400, 500, 600), vals):
            rows.append({'direction': d, 'mesh_frequency_hz': float(f), 'odte_m': float(v)})
    assert multivalued_bands(rows) == [[100.0, 100.0], [400.0, 500.0]]
    s = summarize(rows)
    assert s['multivalued_band_hz'] == [100.0, 500.0]
    assert s['multivalued_bands_hz'] == [[100.0, 100.0], [400.0, 500.0]]


def test_a_grid_past_the_point_limit_is_refused_with_its_count(tmp_path, capsys):
    assert main(['--ratio', '1.0000001', '--out', str(tmp_path / 'x.csv')]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('batch_sweep: error: ratio: ') and 'more than the limit of 100000' in err
    assert len(err.splitlines()) == 1 and os.listdir(tmp_path) == []


def test_frequencies_are_checked_against_the_sims_range(tmp_path, capsys):
    assert main(['--f-stop', '1e9', '--out', str(tmp_path / 'x.csv')]) == 2
    err = capsys.readouterr().err
    assert err.startswith('batch_sweep: error: f_stop: ') and 'mesh_frequency maximum' in err


def test_an_unwritable_output_is_exit_2_with_one_line(tmp_path, capsys):
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    assert main(TINY + ['--out', str(blocker / 'a.csv')]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('batch_sweep: error: out: ') and len(err.splitlines()) == 1
