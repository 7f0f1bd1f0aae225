"""
Scale-out on real Dask processes.

A scheduler and workers started with the ``dask`` CLI on 127.0.0.1 (free ports, no nanny, one
thread, no dashboard), the commands run through ``--cluster`` and compared byte for byte with the
local process pool; workers SIGKILLed while their task runs; ``--cluster local:2``; a small regime
map. No mocks.
"""
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gear_rig_sim.cli import batch_sweep, regime_map
from gear_rig_sim.model.params import ParameterError
from gear_rig_sim.scale.backend import EXIT_CLUSTER_LOST, EXIT_TASK_FAILED
from gear_rig_sim.scale.options import parse_cluster

from helpers import REPO  # noqa: E402
DASK = str(Path(sys.executable).parent / 'dask')

TINY = ['--f-start', '2400', '--f-stop', '2600', '--ratio', '1.05',
        '--settle-steps', '2000', '--average-steps', '1000']
CASES = ['--case', 'nc:clutch_config=NC', '--case', 'cb:clutch_config=CB,excitation=driver',
         '--case', 'ci:clutch_config=CI,excitation=load', '--case', 'co:clutch_config=CO']
#: a task of a few seconds: 4 points of 1.5e6 + 1000 steps (about 1.2 s a case on a free core)
LONG = ['--f-start', '2400', '--f-stop', '2600', '--ratio', '1.05',
        '--settle-steps', '1500000', '--average-steps', '1000', '--no-analysis']


def _env():
    env = dict(os.environ)
    env['PYTHONPATH'] = str(REPO) + (os.pathsep + env['PYTHONPATH']
                                     if env.get('PYTHONPATH') else '')
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class HandCluster:
    """``dask scheduler`` and ``dask worker`` processes, as someone would start them by hand."""

    def __init__(self, workdir: Path):
        self.dir = workdir
        self.dir.mkdir(parents=True, exist_ok=True)
        self.address = f'tcp://127.0.0.1:{_free_port()}'
        self.procs: dict[str, subprocess.Popen] = {}
        self.client = None

    def _start(self, name, args):
        log = open(self.dir / f'{name}.log', 'w')
        self.procs[name] = subprocess.Popen([DASK, *args], stdout=log, stderr=subprocess.STDOUT,
                                            env=_env(), cwd=self.dir)
        log.close()

    def start(self, workers=('w0', 'w1')):
        port = self.address.rsplit(':', 1)[1]
        self._start('scheduler', ['scheduler', '--host', '127.0.0.1', '--port', port,
                                  '--no-dashboard'])
        for w in workers:
            self.add_worker(w)
        from distributed import Client
        self.client = Client(self.address, timeout=30)
        self.wait_workers(len(workers))
        return self

    def add_worker(self, name):
        self._start(name, ['worker', self.address, '--no-nanny', '--nthreads', '1',
                           '--no-dashboard', '--host', '127.0.0.1', '--name', name,
                           '--local-directory', str(self.dir / name)])

    def wait_workers(self, n, timeout=60):
        deadline = time.monotonic() + timeout
        while len(self.client.nthreads()) != n:
            assert time.monotonic() < deadline, f'{n} workers did not connect'
            time.sleep(0.1)

    def worker_address(self, name):
        for addr, w in self.client.scheduler_info(n_workers=-1)['workers'].items():
            if w.get('name') == name:
                return addr
        return None

    def busy(self, name) -> bool:
        addr = self.worker_address(name)
        return bool(addr and self.client.processing().get(addr))

    def kill(self, name):
        p = self.procs[name]
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)

    def close(self):
        if self.client is not None:
            self.client.close(timeout=5)
        for name in reversed(list(self.procs)):
            p = self.procs[name]
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=10)
        leftover = [n for n, p in self.procs.items() if p.poll() is None]
        assert not leftover, f'still running: {leftover}'


@pytest.fixture(scope='module')
def cluster(tmp_path_factory):
    c = HandCluster(tmp_path_factory.mktemp('dask'))
    try:
        yield c.start()
    finally:
        c.close()


@pytest.fixture
def fresh_cluster(tmp_path):
    c = HandCluster(tmp_path / 'dask')
    try:
        yield c
    finally:
        c.close()


def _files(d: Path, pattern='*'):
    return {p.name: p.read_bytes() for p in sorted(d.glob(pattern)) if p.suffix in ('.csv',
                                                                                    '.npz')}


def _batch(args, out_dir: Path, capsys=None):
    out_dir.mkdir(parents=True, exist_ok=True)
    rc = batch_sweep.main(args + ['--out', str(out_dir / 'b.csv')])
    err = capsys.readouterr().err if capsys else ''
    return rc, err


def _spawn_batch(args, out: Path, **kw):
    return subprocess.Popen([sys.executable, '-m', 'gear_rig_sim.cli.batch_sweep', *args,
                             '--out', str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=_env(), start_new_session=True, **kw)


def _wait_for(pred, timeout, what, proc=None):
    deadline = time.monotonic() + timeout
    while not pred():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f'the command ended before {what}: {proc.communicate()}')
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.05)


def _stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)     # its own session: the command and its pool
        proc.wait(timeout=10)


def test_cluster_option_is_checked_like_any_other_input(tmp_path, capsys):
    assert parse_cluster('local:3').local_workers == 3
    assert parse_cluster('tcp://127.0.0.1:8786').address == 'tcp://127.0.0.1:8786'
    for bad in ('local:0', 'local:x', '127.0.0.1:8786', 'tcp://host', 'tcp://h:99999'):
        with pytest.raises(ParameterError):
            parse_cluster(bad)
    rc = batch_sweep.main(TINY + ['--cluster', 'nowhere', '--out', str(tmp_path / 'x.csv')])
    assert rc == 2 and 'error: cluster:' in capsys.readouterr().err
    rc = batch_sweep.main(TINY + ['--cluster', 'local:2', '--jobs', '2',
                                  '--out', str(tmp_path / 'x.csv')])
    assert rc == 2 and 'error: jobs:' in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_four_cases_through_the_cluster_are_the_local_pools_bytes(cluster, tmp_path, capsys):
    rc, err = _batch(TINY + CASES + ['--cluster', cluster.address], tmp_path / 'dask', capsys)
    assert rc == 0, err
    # printed once, as the scheduler reports it (its HTTP server runs even with --no-dashboard)
    assert err.count('batch_sweep: dashboard: http://127.0.0.1:') == 1
    rc, err = _batch(TINY + CASES + ['--jobs', '2'], tmp_path / 'pool', capsys)
    assert rc == 0, err
    got, want = _files(tmp_path / 'dask'), _files(tmp_path / 'pool')
    assert sorted(got) == sorted(f'b_{c}{s}' for c in ('nc', 'cb', 'ci', 'co')
                                 for s in ('.csv', '_spectra.npz'))
    assert got == want


def test_a_case_that_raises_on_its_worker_is_named_and_the_others_complete(cluster, tmp_path,
                                                                           capsys):
    args = batch_sweep.build_parser().parse_args(
        TINY + ['--no-analysis', '--case', 'a:clutch_config=NC', '--case', 'bad:backlash=2e-4',
                '--case', 'c:clutch_config=CB', '--out', str(tmp_path / 'r.csv')])
    jobs = batch_sweep.plan_jobs(args)
    jobs[1].spec.values['backlash'] = -1.0      # past the client's check: it reaches the worker
    cl = parse_cluster(cluster.address)
    import io
    for where, kw in (('dask', {'cluster': cl}), ('here', {'n_proc': 1})):
        err = io.StringIO()
        for p in tmp_path.glob('r_*'):
            p.unlink()
        rc = batch_sweep.run_jobs(jobs, [], False, err, **kw)
        text = err.getvalue()
        assert rc == EXIT_TASK_FAILED, (where, text)
        assert 'batch_sweep: bad: failed where it ran: ParameterError: backlash:' in text
        assert sorted(p.name for p in tmp_path.glob('r_*.csv')) == ['r_a.csv', 'r_c.csv']


@pytest.mark.slow
def test_a_worker_killed_mid_task_its_case_reruns_elsewhere_with_the_same_bytes(
        fresh_cluster, tmp_path):
    c = fresh_cluster.start()
    cases = ['--case', 'nc:clutch_config=NC', '--case', 'cb:clutch_config=CB,excitation=driver']
    (tmp_path / 'k').mkdir()
    proc = _spawn_batch(LONG + cases + ['--cluster', c.address], tmp_path / 'k' / 'b.csv',
                        cwd=tmp_path)
    try:
        _wait_for(lambda: c.busy('w0'), 60, 'a task on w0', proc)
        c.kill('w0')
        out, err = proc.communicate(timeout=90)
    finally:
        _stop(proc)
    assert proc.returncode == 0, err
    assert c.worker_address('w0') is None
    rc, err2 = _batch(LONG + cases + ['--jobs', '2'], tmp_path / 'pool')
    assert rc == 0
    got = _files(tmp_path / 'k')
    assert len(got) == 2 and got == _files(tmp_path / 'pool')


@pytest.mark.slow
def test_every_worker_lost_exits_4_with_one_line_and_keeps_the_finished_case(fresh_cluster,
                                                                             tmp_path):
    c = fresh_cluster.start()
    out = tmp_path / 'b.csv'
    cases = ['--case', 'short:settle_steps=2000', '--case', 'long1:clutch_config=CB',
             '--case', 'long2:clutch_config=CI']
    proc = _spawn_batch(LONG + cases + ['--cluster', c.address, '--cluster-timeout', '2'], out,
                        cwd=tmp_path)
    try:
        _wait_for(lambda: (tmp_path / 'b_short.csv').exists() and c.busy('w0')
                  and c.busy('w1'), 60, 'the short case written and both workers busy', proc)
        c.kill('w0')
        c.kill('w1')
        _, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode == EXIT_CLUSTER_LOST, err
    lines = err.strip().splitlines()
    assert lines[-1].startswith('batch_sweep: error: cluster: no worker at the Dask scheduler at '
                                f'{c.address} for 2 s; gave up with 1/3 cases finished'), err
    assert 'Traceback' not in err
    assert sorted(p.name for p in tmp_path.glob('b_*')) == ['b_short.csv', 'b_short.json']


def test_sigint_on_the_local_pool_keeps_the_finished_cases(tmp_path):
    out = tmp_path / 'b.csv'
    # the long case runs ~1 min: the command must stop it rather than wait for it
    proc = _spawn_batch(LONG + ['--jobs', '2', '--case', 'short:settle_steps=2000',
                                '--case', 'long:settle_steps=60000000'], out, cwd=tmp_path)
    try:
        _wait_for(lambda: (tmp_path / 'b_short.json').exists(), 60, 'the short case', proc)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        stopped_in = time.monotonic() - t0
    finally:
        _stop(proc)
    assert proc.returncode == 130, err
    assert stopped_in < 10
    assert 'interrupted; 1 of 2 cases had finished and are written' in err
    assert sorted(p.name for p in tmp_path.glob('b_*')) == ['b_short.csv', 'b_short.json']


def test_local_cluster_of_two_needs_nothing_else(tmp_path, capsys):
    two = TINY + ['--case', 'nc:clutch_config=NC', '--case', 'cb:clutch_config=CB']
    rc, err = _batch(two + ['--cluster', 'local:2'], tmp_path / 'local', capsys)
    assert rc == 0, err
    assert 'dashboard: http://127.0.0.1:' in err
    rc, err = _batch(two + ['--jobs', '1'], tmp_path / 'here', capsys)
    assert rc == 0, err
    got = _files(tmp_path / 'local')
    assert len(got) == 4 and got == _files(tmp_path / 'here')


def test_a_small_regime_map_through_the_cluster_equals_the_local_map(cluster, tmp_path, capsys):
    args = ['--parameter', 'clutch_stiffness', '--log-range', '1e3:1e7:3', '--clutch-config',
            'CB', '--excitation', 'driver', '--f-start', '2400', '--f-stop', '2700',
            '--ratio', '1.05', '--settle-steps', '3000', '--average-steps', '1000',
            '--poincare-periods', '8']
    for name, extra in (('dask', ['--cluster', cluster.address]), ('here', ['--jobs', '1'])):
        (tmp_path / name).mkdir()
        rc = regime_map.main(args + extra + ['--out', str(tmp_path / name / 'm.csv')])
        assert rc == 0, capsys.readouterr().err
    got, want = _files(tmp_path / 'dask'), _files(tmp_path / 'here')
    assert sorted(got) == ['m.csv', 'm_00.csv', 'm_01.csv', 'm_02.csv']
    assert got == want
    lines = (tmp_path / 'dask' / 'm.csv').read_text().splitlines()
    assert len(lines) == 1 + 3 * 3                      # 3 values x 3 frequencies
    assert (tmp_path / 'dask' / 'm.png').read_bytes()[:4] == b'\x89PNG'
