"""
The batch_sweep console script as a process.

The same sweep as in process, exit 2 on bad input, and SIGINT that keeps the finished points.
"""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path


from gear_rig_sim.sweep.results import CSV_COLUMNS, read_csv
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep

REQUIRED_COLUMNS = (
    'direction', 'mesh_frequency_hz', 'odte_m', 'dte_rms_m', 'dte_mean_m', 'dte_min_m',
    'dte_max_m', 'backside_contact_fraction', 'separation_fraction',
    'clutch_in_disengaged_fraction', 'clutch_out_disengaged_fraction')

# a tiny grid: 2400 and 2520 Hz, up then down, 3000 steps a point
TINY = ['--f-start', '2400', '--f-stop', '2600', '--ratio', '1.05',
        '--settle-steps', '2000', '--average-steps', '1000']
TINY_SPEC = dict(f_start=2400.0, f_stop=2600.0, ratio=1.05, settle_steps=2000, average_steps=1000)


def console_script(name):
    """Return the console script pip generated for this interpreter's environment."""
    path = Path(sys.prefix) / 'bin' / name
    if path.is_file():
        return str(path)
    found = shutil.which(name)
    assert found, f'{name} is not installed: run `make build`'
    return found


def assert_rows_equal(got, expected):
    """Exactly equal, column by column: the command runs the same kernel on the same spec."""
    assert len(got) == len(expected)
    for i, (g, e) in enumerate(zip(got, expected)):
        for k in CSV_COLUMNS:
            assert g[k] == e[k], (i, k, g[k], e[k])


def test_console_script_runs_the_same_sweep_and_exits_2_on_bad_input(tmp_path):
    exe = console_script('batch_sweep')
    out = tmp_path / 'sub.csv'
    done = subprocess.run([exe, *TINY, '--out', str(out)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert_rows_equal(read_csv(out), run_sweep(SweepSpec({}, **TINY_SPEC)))
    bad = tmp_path / 'bad'
    bad.mkdir()
    done = subprocess.run([exe, *TINY, '--set', 'backlash=-1', '--out', str(bad / 'x.csv')],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.startswith('batch_sweep: error: backlash: ')
    assert os.listdir(bad) == []


def test_sigint_writes_the_points_it_finished(tmp_path):
    """A real SIGINT to the console script: the finished points are on disk, exit 130."""
    import signal
    import time
    import psutil
    # a run of one point first: the kernel is compiled and cached, and its CPU time is what
    # the imports and the start cost on this machine now
    warm = psutil.Popen([console_script('batch_sweep'), '--f-start', '1000', '--f-stop', '1000',
                         '--settle-steps', '100', '--average-steps', '100', '--no-analysis',
                         '--out', str(tmp_path / 'warm.csv')], stderr=subprocess.PIPE)
    start_cpu = 0.0
    while warm.poll() is None:
        start_cpu = max(start_cpu, sum(warm.cpu_times()[:2]))
        time.sleep(0.05)
    assert warm.returncode == 0, warm.stderr.read()
    out = tmp_path / 'long.csv'
    proc = subprocess.Popen([console_script('batch_sweep'), '--f-start', '1000', '--f-stop',
                             '5000', '--ratio', '1.001', '--settle-steps', '20000',
                             '--average-steps', '5000', '--direction', 'up', '--no-analysis',
                             '--out', str(out)], stderr=subprocess.PIPE, text=True)
    # interrupt once the process has worked long enough to be past its start and several
    # points (CPU time it spent, not a wall-clock guess)
    child = psutil.Process(proc.pid)
    deadline = time.monotonic() + 120
    while sum(child.cpu_times()[:2]) < start_cpu + 2.0 and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    rows = read_csv(out)
    assert len(rows) >= 1
    ref = run_sweep(SweepSpec({}, 1000.0, float(rows[-1]['mesh_frequency_hz']), 1.001, 'up',
                              20000, 5000))
    assert_rows_equal(rows, ref)
    summary = json.loads(out.with_suffix('.json').read_text())
    assert summary['outcome'] == 'interrupted' and summary['rows'] == len(rows)
