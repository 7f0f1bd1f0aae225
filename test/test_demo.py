"""The README's main job, reduced: three processes, a recorded sweep, consistent outputs."""
import csv
import json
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
