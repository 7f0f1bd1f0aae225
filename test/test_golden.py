"""The golden sweeps: batch_sweep's CSV bytes for a fixed small grid in every clutch configuration.

The files in ``test/golden/`` were written by ``batch_sweep`` before the package was reorganised
into layers; these tests keep every later change honest about the numbers and their bytes. The
demo's grid is there too: the demo's ROS sweep must write the same bytes (``test_demo.py``).
"""
from pathlib import Path

import pytest

from gear_rig_sim.cli.batch_sweep import main

GOLDEN = Path(__file__).parent / 'golden'
GRID = ['--f-start', '2000', '--f-stop', '2600', '--ratio', '1.05', '--settle-steps', '5000',
        '--average-steps', '2000', '--excitation', 'driver']


@pytest.mark.parametrize('config', ['NC', 'CI', 'CO', 'CB'])
def test_batch_sweep_writes_the_golden_bytes(tmp_path, config):
    out = tmp_path / f'{config}.csv'
    assert main([*GRID, '--clutch-config', config, '--out', str(out)]) == 0
    assert out.read_bytes() == (GOLDEN / f'golden_{config}.csv').read_bytes()
