"""The README's main job, reduced: three processes, a recorded sweep, consistent outputs."""
import csv
import json
from contextlib import nullcontext
from pathlib import Path

import pytest

from helpers import GOLDEN

from gear_rig_sim.cli import demo
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep
from gear_rig_sim.sweep.results import CSV_COLUMNS, read_csv


@pytest.mark.slow
def test_demo_leaves_a_consistent_run_folder(tmp_path, capsys):
    args = ['--out', str(tmp_path), '--f-start', '2100', '--f-stop', '2400', '--ratio', '1.05',
            '--settle-steps', '20000', '--average-steps', '5000']
    assert demo.main(args) == 0
    out = capsys.readouterr().out
    (run,) = list(tmp_path.iterdir())
    assert str(run) in out and 'rerun ' in out
    for name in ('bag/metadata.yaml', 'sweep.csv', 'sweep.json', 'odte_vs_fm.png'):
        assert (run / name).is_file(), name
    assert (run / 'odte_vs_fm.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    rows = read_csv(run / 'sweep.csv')
    # the golden bytes, written by batch_sweep for this grid before the package was reorganised:
    # every classic column is unchanged, and the analysis columns follow them
    golden = GOLDEN / 'golden_demo_test_NC.csv'
    with open(run / 'sweep.csv', newline='') as fh, open(golden, newline='') as gh:
        assert [r[:len(CSV_COLUMNS)] for r in csv.reader(fh)] == list(csv.reader(gh))
    assert (run / 'sweep_spectra.npz').is_file()
    # the ROS sweep is the offline sweep, point for point
    offline = run_sweep(SweepSpec(f_start=2100, f_stop=2400, ratio=1.05, direction='updown',
                                  settle_steps=20000, average_steps=5000))
    assert [r['odte_m'] for r in rows] == [r['odte_m'] for r in offline]
    # the bag holds every point's result and every DTE batch, readable by rosbags
    from rosbags.highlevel import AnyReader
    with AnyReader([Path(run / 'bag')]) as reader:
        odte = {}
        batches = 0
        for conn, _, raw in reader.messages():
            if conn.topic == '/sweep/odte':
                msg = reader.deserialize(raw, conn.msgtype)
                odte[round(msg.velocity[0], 6), msg.name[0]] = msg.position[0]
            elif conn.topic == '/dte_batch':
                batches += reader.deserialize(raw, conn.msgtype).layout.dim[0].size
    assert len(odte) == len(rows)
    for r in rows:
        assert odte[round(r['mesh_frequency_hz'], 6), f'odte_{r["direction"]}'] == r['odte_m']
    summary = json.loads((run / 'sweep.json').read_text())
    # every integration step of the sweep is in the bag
    assert batches == summary['timing']['sim_steps'] == len(rows) * 25000
    # and the Rerun recording holds the same sweep and the full-rate DTE
    from rerun.chunk import RrdReader
    counts = {}
    for chunk in RrdReader(run / 'rig.rrd').stream().to_chunks():
        if not chunk.is_static:
            counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
    for d in ('up', 'down'):
        assert counts[f'/sweep/odte/{d}'] == sum(r['direction'] == d for r in rows)
    assert counts['/dte/dte'] == batches


@pytest.mark.parametrize('args,named', [
    (['--ratio', '0.9'], 'ratio: 0.9 must be > 1'),
    (['--average-steps', '0'], 'average_steps: '),
    (['--settle-steps', 'x'], "argument --settle-steps: invalid int value: 'x'"),
    (['--bogus'], 'unrecognized arguments: --bogus'),
    (['--out', '{tmp}/a_file/runs'], 'out: cannot create'),     # under a regular file
    (['--out', '/proc/gear_rig_sim_runs'], 'out: cannot create'),
])
def test_bad_arguments_and_unwritable_outputs_exit_2_with_one_line_and_start_nothing(
        tmp_path, capsys, args, named):
    (tmp_path / 'a_file').write_text('x')
    args = [a.format(tmp=tmp_path) for a in args]
    if '--out' not in args:
        args += ['--out', str(tmp_path / 'runs')]
    with pytest.raises(SystemExit) if args[0] in ('--settle-steps', '--bogus') else nullcontext():
        assert demo.main(args) == 2
    captured = capsys.readouterr()
    assert captured.err.count('\n') == 1 and captured.err.startswith('demo: error: ')
    assert named in captured.err, captured.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ['a_file']
    assert 'ROS domain' not in captured.out


def test_the_demo_runs_on_the_users_ros_domain_id_and_claims_one_only_when_unset(capsys):
    domain, lock, how = demo.choose_domain({'ROS_DOMAIN_ID': '42'})
    assert (domain, lock) == (42, None) and 'ROS_DOMAIN_ID' in how
    domain, lock, how = demo.choose_domain({})
    try:
        assert lock is not None and 1 <= domain <= 100 and 'private' in how
    finally:
        lock.close()
    with pytest.raises(demo.ParameterError, match='ROS_DOMAIN_ID'):
        demo.choose_domain({'ROS_DOMAIN_ID': 'abc'})
    with pytest.raises(SystemExit):
        demo.main(['--help'])
    assert 'ROS domain ROS_DOMAIN_ID if it is set, else on a private one' in ' '.join(
        capsys.readouterr().out.split())
