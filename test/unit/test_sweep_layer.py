"""The sweep layer without ROS: batches to rows bit for bit, the tick plan, the settings table."""

import numpy as np
import pytest


from gear_rig_sim.common import interface as ifc
from gear_rig_sim.model import GearPair
from gear_rig_sim.model import kernel as K
from gear_rig_sim.sweep.summary import summarize
from gear_rig_sim.model.metrics import accumulate_samples, from_accumulator, new_accumulator
from gear_rig_sim.model.params import ParameterError
from gear_rig_sim.model.rig import Rig
from gear_rig_sim.sweep.results import CSV_COLUMNS
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep

#: Across the NC resonance with small windows (48 points, 1.2e6 steps).
NC = dict(f_start=2000.0, f_stop=3200.0, ratio=1.02, direction='updown', settle_steps=20000,
          average_steps=5000)


def spec(values=None, **sweep):
    return SweepSpec(values=dict(values or {}), **{**NC, **sweep})


@pytest.fixture(scope='module')
def nc_reference():
    return run_sweep(spec())


@pytest.mark.parametrize('values', [{}, {'clutch_config': 'CB', 'excitation': 'driver'}])
def test_accumulate_samples_is_the_kernel_bit_for_bit(values):
    g = GearPair.from_values(values)
    rig = Rig(g, 2600.0)
    rig.run(30000)
    acc = new_accumulator()
    K.init_accumulator(rig.y, rig.clock, g.p, acc)
    before = acc[K.A_LAST_DTE]
    dte = np.empty(7777)
    rig.run(dte.size, dte_out=dte, acc=acc)
    mine = accumulate_samples(dte, before, g.half_backlash)
    dte_part = [K.A_N, K.A_SUM_DDTE2, K.A_SUM_DTE, K.A_SUM_DTE2, K.A_MIN, K.A_MAX,
                K.A_BACKSIDE, K.A_SEPARATED, K.A_LAST_DTE, K.A_REF]
    np.testing.assert_array_equal(mine[dte_part], acc[dte_part])
    for i in set(range(K.A_SIZE)) - set(dte_part) - {K.A_LAST_IN, K.A_LAST_OUT}:
        mine[i] = acc[i]
    assert from_accumulator(mine) == from_accumulator(acc)


def test_tick_plan_makes_the_average_window_one_tick():
    from gear_rig_sim.sweep.ticks import MAX_CALL_TICKS, tick_plan
    assert tick_plan(100_000, 10_000) == [(10_000, 11)]
    assert tick_plan(0, 5000) == [(5000, 1)]
    assert tick_plan(7000, 3000) == [(3000, 2), (1000, 1), (3000, 1)]
    assert tick_plan(500, 3000) == [(500, 1), (3000, 1)]
    big = tick_plan(1000 * 1000, 1000)
    assert sum(k for _, k in big) == 1001 and max(k for _, k in big) <= MAX_CALL_TICKS
    for settle, avg in ((100_000, 10_000), (7000, 3000), (12345, 678), (0, 1)):
        plan = tick_plan(settle, avg)
        assert sum(s * k for s, k in plan) == settle + avg and plan[-1][0] == avg


def test_point_layout_constants_follow_the_csv_columns():
    S = ifc
    assert S.POINT_FIELDS == tuple(c for c in CSV_COLUMNS if c != 'status')
    assert S.POINT_SIZE == len(S.POINT_FIELDS) + len(S.POINT_ANALYSIS_FIELDS)
    from gear_rig_sim.response.point import ANALYSIS_COLUMNS
    assert set(S.POINT_ANALYSIS_FIELDS) == set(ANALYSIS_COLUMNS)
    assert S.P_AMP_MESH_ORDER_0P5 == len(S.POINT_FIELDS)
    for name, idx in [(n, getattr(S, n)) for n in dir(S) if n.startswith('P_')]:
        assert 0 <= idx < S.POINT_SIZE, name
    assert S.POINT_FIELDS[S.P_ODTE] == 'odte_m'
    assert S.POINT_FIELDS[S.P_GEAR2_DISPLACEMENT] == 'gear2_displacement_rad'
    assert S.POINT_FIELDS[S.P_CLUTCH_IN_EVENTS] == 'clutch_in_disengage_events'


@pytest.mark.parametrize('params,name,words', [
    ({'f_start': 5000.0, 'f_stop': 1000.0}, 'f_start', 'above f_stop'),
    ({'f_start': 2000.0, 'f_stop': 2000.0, 'points': 3}, 'points', 'below f_stop'),
    ({'direction': 'sideways'}, 'direction', 'sideways'),
    ({'points': 1}, 'points', '>= 2'),
    ({'sim_parameters': ['backlash=-1']}, 'sim_parameters', 'backlash'),
    ({'sim_parameters': ['gearz=3']}, 'sim_parameters', 'unknown parameter'),
    ({'sim_parameters': ['mesh_frequency=3000']}, 'sim_parameters', 'sweep grid'),
    ({'output_dir': '/nonexistent/dir'}, 'output_dir', 'not a directory'),
])
def test_bad_sweep_parameters_are_refused_by_name(params, name, words, tmp_path):
    from gear_rig_sim.sweep.settings import make_config, PARAMETERS
    values = {p.name: p.default for p in PARAMETERS}
    values.update({"output_dir": str(tmp_path), **params})
    with pytest.raises(ParameterError) as err:
        make_config(values)
    assert err.value.name == name and words in str(err.value), str(err.value)


def test_points_parameter_gives_a_log_grid(tmp_path):
    from gear_rig_sim.sweep.settings import make_config, PARAMETERS
    values = {p.name: p.default for p in PARAMETERS}
    values.update(output_dir=str(tmp_path), f_start=1000.0, f_stop=4000.0, points=5)
    cfg = make_config(values)
    grid = [f for d, f in cfg.plan(50) if d == 'up']
    assert len(grid) == 5
    np.testing.assert_allclose(grid, [1000, 1414.2135, 2000, 2828.427, 4000], rtol=1e-6)


def test_nc_resonance_jumps_up_on_the_up_sweep_only(nc_reference):
    """
    Check what the model gives across the NC resonance.

    The in-process sweep equals this reference bit for bit: the up branch jumps up between 2208
    and 2252 Hz, the down branch stays on the upper branch to 2000 Hz, so the curve is
    multi-valued there.
    """
    s = summarize(nc_reference)
    up, down = s['jumps']['up'], s['jumps']['down']
    assert len(up) == 1 and up[0]['kind'] == 'up'
    assert up[0]['from_hz'] == pytest.approx(2208.16, abs=0.01)
    assert up[0]['to_hz'] == pytest.approx(2252.32, abs=0.01)
    assert up[0]['ratio'] > 2.0
    assert down == []
    assert s['multivalued_band_hz'] == pytest.approx([2000.0, 2208.16], abs=0.01)
    assert s['peaks']['down']['mesh_frequency_hz'] == 2000.0


def test_rpm_speeds_become_mesh_frequencies_with_the_sims_teeth(tmp_path):
    from gear_rig_sim.sweep.settings import make_config, PARAMETERS
    values = {p.name: p.default for p in PARAMETERS}
    values.update(output_dir=str(tmp_path), f_start=2400.0, f_stop=3600.0, ratio=1.5,
                  speed_unit='rpm', direction='up')
    cfg = make_config(values)
    assert cfg.plan(50) == [('up', 2000.0), ('up', 3000.0)]      # 2400 rpm x 50 teeth / 60
    assert cfg.plan(25) == [('up', 1000.0), ('up', 1500.0)]
