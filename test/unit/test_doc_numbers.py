"""Numbers quoted in the docs, recomputed from the code that the docs describe."""
import re


import numpy as np
import pytest

from helpers import REPO

from gear_rig_sim.model import kernel as K
from gear_rig_sim.model.gear_pair import GearPair
from gear_rig_sim.model.rig import Rig
from gear_rig_sim.sweep.grid import PAPER, sweep_plan
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep

DOCS = REPO / 'docs'


def test_the_sweep_docs_example_line_is_what_the_cb_driver_sweep_logs():
    """
    Check the point of the config/sweep_cb_driver.yaml sweep that docs/sweep.md quotes.

    The sweep_node's results are batch_sweep's bit for bit, so the first 13 up points give it.
    """
    line = re.search(r'point (\d+)/(\d+) +up +([\d.]+) Hz +ODTE ([\d.e+-]+) m +\(([\d.]+) %\)',
                     (DOCS / 'sweep.md').read_text())
    index, total, hz, odte, pct = line.groups()
    spec = dict(PAPER.as_dict(), direction='up', f_stop=float(hz) + 0.01)
    rows = run_sweep(SweepSpec(**spec, values={'clutch_config': 'CB', 'excitation': 'driver'}))
    row = rows[int(index) - 1]           # the log counts points from 1
    assert f'{row["mesh_frequency_hz"]:.2f}' == hz
    assert f'{row["odte_m"]:.4e}' == odte
    assert int(total) == len(sweep_plan(PAPER.f_start, PAPER.f_stop, PAPER.ratio, 'updown'))
    assert f'{100 * int(index) / int(total):.1f}' == pct


@pytest.mark.slow
def test_the_model_docs_theta1_drift_in_the_nc_driver_sweep():
    """
    Check the drift of theta1 that docs/model.md quotes.

    In a full NC sweep with driver excitation theta1 (the window mean, gear1_displacement_rad)
    reaches the quoted angle.
    """
    quoted = re.search(r'driver\s+excitation θ1 reaches −([\d.]+) rad',
                       (DOCS / 'model.md').read_text()).group(1)
    rows = run_sweep(SweepSpec(values={'clutch_config': 'NC', 'excitation': 'driver'}))
    lowest = min(r['gear1_displacement_rad'] for r in rows)
    assert f'{-lowest:.{len(quoted.split(".")[1])}f}' == quoted


def windup_margin():
    """
    Ti/Kc over the largest excursion of the input clutch's wind-up below Ti/Kc.

    Over every step of every measured window of the paper's CB sweep with driver excitation.
    """
    model = GearPair.from_values({'clutch_config': 'CB', 'excitation': 'driver'})
    static = model.values['input_torque'] / model.values['clutch_stiffness']
    plan = sweep_plan(PAPER.f_start, PAPER.f_stop, PAPER.ratio, 'updown')
    rig = Rig(model, plan[0][1])
    out, acc, none = np.empty(K.O_SIZE), np.zeros(K.A_SIZE), np.empty(0)
    lowest, where = static, None
    for direction, f in plan:
        rig.set_mesh_frequency(f)
        rig.run(PAPER.settle_steps)
        K.init_accumulator(rig.y, rig.clock, model.p, acc)
        for _ in range(PAPER.average_steps):
            K.advance(rig.y, rig.clock, model.p, 1, none, acc)
            K.observe(rig.y, rig.clock, model.p, out)
            if out[K.O_CLUTCH_IN_WINDUP] < lowest:
                lowest, where = out[K.O_CLUTCH_IN_WINDUP], (direction, f)
    return static, static / (static - lowest), where


@pytest.mark.slow
def test_the_model_docs_clutch_windup_margin_in_the_cb_driver_sweep():
    text = ' '.join((DOCS / 'model.md').read_text().split())
    quoted = int(re.search(r'Ti/Kc = 0\.01 rad is about (\d+) times', text).group(1))
    static, margin, where = windup_margin()
    assert static == pytest.approx(0.01)
    assert round(margin) == quoted, (margin, where)
