"""
The golden sweeps: batch_sweep's CSV bytes for a fixed small grid in every clutch configuration.

The files in ``test/golden/`` were written by ``batch_sweep`` before the package was reorganised
into layers; these tests keep every later change honest about the numbers and their bytes. The
demo's grid is there too: the demo's ROS sweep must write the same bytes (``test_demo.py``).
"""
import csv

import pytest

from helpers import GOLDEN

from gear_rig_sim.cli.batch_sweep import main
from gear_rig_sim.sweep.results import CSV_COLUMNS

GRID = ['--f-start', '2000', '--f-stop', '2600', '--ratio', '1.05', '--settle-steps', '5000',
        '--average-steps', '2000', '--excitation', 'driver']


@pytest.mark.parametrize('config', ['NC', 'CI', 'CO', 'CB'])
def test_batch_sweep_writes_the_golden_bytes(tmp_path, config):
    out = tmp_path / f'{config}.csv'
    assert main([*GRID, '--clutch-config', config, '--out', str(out), '--no-analysis']) == 0
    assert out.read_bytes() == (GOLDEN / f'golden_{config}.csv').read_bytes()


@pytest.mark.parametrize('config', ['NC', 'CB'])
def test_the_analysis_leaves_every_classic_column_as_it_was(tmp_path, config):
    out = tmp_path / f'{config}.csv'
    assert main([*GRID, '--clutch-config', config, '--out', str(out),
                 '--poincare-periods', '16']) == 0
    with open(out, newline='') as fh:
        analysed = list(csv.reader(fh))
    with open(GOLDEN / f'golden_{config}.csv', newline='') as fh:
        golden = list(csv.reader(fh))
    n = len(CSV_COLUMNS)
    assert [r[:n] for r in analysed] == golden
    assert analysed[0][n:] == ['amp_mesh_order_0p5_m', 'amp_mesh_order_1_m', 'amp_mesh_order_2_m',
                               'amp_mesh_order_3_m', 'response_class', 'poincare_period',
                               'lyapunov_exponent_per_s']
    assert (tmp_path / f'{config}_spectra.npz').is_file()
