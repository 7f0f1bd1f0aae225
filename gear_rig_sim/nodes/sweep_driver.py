"""
One sweep, driven through a :class:`SimClient`: prepare the sim, step every point, collect.

Stepped mode (exact): the sim is paused, reset at the first point and stepped one ~/step call
after another; each point's windows are ticks the sweep chose (``sweep/ticks.py``), so the rows
are bit for bit ``batch_sweep``'s. Live mode: the sim plays at its own pace and each point is
measured from the first tick that runs at its speed. The pure parts (the stream check, a row
from batches, the tick plan) are in ``gear_rig_sim/sweep/``; this module is the ROS sequence.
"""
from __future__ import annotations

import time

from ..common import interface as ifc
from ..model.params import MODEL_PARAMETERS, ParameterError
from ..sweep.run import SweepRun
from ..sweep.runner import fault_row, point_row as leading_columns
from ..model.gear_pair import GearPair
from ..response.point import empty_side
from ..sweep.stream import BatchStream, Expected, StreamError, analyse_batches, point_row
from ..sweep.ticks import Call, step_calls, tick_plan
from .sim_client import SimClient, SweepError

#: Sim parameters the sweep changes on its own account, restored when it ends.
#: real_time_factor 0 only thins the sim's state topics while it is stepped (paused).
RESTORED = ('paused', 'steps_per_tick', 'step_ticks', 'speed_ramp_rate', 'real_time_factor')


class StepFault(Exception):
    """The sim answered ~/step with a numerical fault (the text says where)."""


class SweepDriver:
    """Runs ``run`` (a :class:`SweepRun`) on the sim behind ``sim``; rows go to ``emit``."""

    def __init__(self, run: SweepRun, sim: SimClient, emit, log):
        self.run = run
        self.sim = sim
        self.emit = emit          # emit(row, call, end_time, publish=True)
        self.log = log

    def arm(self, name: str) -> None:
        self.sim.arm(name, getattr(self.run.cfg, name))

    async def set(self, values: dict, point: str, what: str, fut=None) -> None:
        """One atomic change of the sim (already sent if ``fut`` is given)."""
        if fut is None:
            fut = self.send(values)
        await self.sim.await_set(fut, values, point, what)
        if self.run.rev_latest is not None:
            self.run.rev_latest += 1

    def send(self, values: dict):
        self.run.current.update(values)
        return self.sim.send_set(values)

    # ------------------------------------------------------------------ before the first point
    async def prepare(self) -> None:
        """Find the sim, pause it, set its parameters, reset it at the first point."""
        run, cfg, sim = self.run, self.run.cfg, self.sim
        self.arm('sim_timeout')
        self.log.info(f'waiting for {cfg.sim_node}')
        await sim.until(sim.interface_ready, f'{cfg.sim_node} (its parameter services, ~/pause, '
                        f'~/step, ~/reset and {sim.topic})')
        sim.ready = run.sim_ready = True
        self.arm('point_timeout')
        old = await sim.get(list(RESTORED) + ['mesh_frequency'])
        live = cfg.mode == 'live'
        values = dict(cfg.sim_values)
        values['speed_ramp_rate'] = 0.0
        if live:
            run.tick_steps = int(old['steps_per_tick'])
            for name in ('settle_steps', 'average_steps'):
                if getattr(cfg, name) % run.tick_steps:
                    raise SweepError(
                        f'before the first point: {name} = {getattr(cfg, name)} is not a whole '
                        f"number of the sim's ticks (steps_per_tick = {run.tick_steps}); "
                        'live mode measures whole ticks')
            run.current = dict(old)
            run.restore = {k: old[k] for k in ('paused', 'speed_ramp_rate')}
            ticks = run.ticks()
        else:
            ok, reply = await sim.call('pause')
            if not ok:
                raise SweepError(f'before the first point: {cfg.sim_node}/pause failed: '
                                 f'{reply["text"]}')
            run.current = dict(old, paused=True)
            # what the sweep changes on its own account goes back when it ends
            run.restore = {k: old[k] for k in RESTORED}
            ticks = tick_plan(cfg.settle_steps, cfg.average_steps)
            values.update(real_time_factor=0.0, steps_per_tick=ticks[0][0],
                          step_ticks=ticks[0][1])
        teeth = values.get('gear1_teeth') or (await sim.get(['gear1_teeth']))['gear1_teeth']
        run.teeth = int(teeth)
        try:
            run.plan = cfg.plan(run.teeth)
        except ParameterError as exc:
            raise SweepError(f'before the first point: {exc}') from None
        values['mesh_frequency'] = float(run.plan[0][1])
        # everything in one atomic change: a refusal leaves the sim as it was
        await self.set(values, 'before the first point: ', 'the sweep settings')
        run.model_values = await sim.get([p.name for p in MODEL_PARAMETERS])
        if cfg.analysis is not None:
            run.model = GearPair.from_values(run.model_values)
        sim.inbox.clear()
        ok, reply = await sim.call('reset')
        if not ok or not isinstance(reply.get('tick'), int) or not isinstance(
                reply.get('epoch'), int):
            raise SweepError(f'before the first point: {cfg.sim_node}/reset answered {ok}, '
                             f'{reply.get("text")!r} (expected a sim_node reply with its tick '
                             'and epoch)')
        run.t_swept = time.monotonic()
        run.stream = BatchStream(next_seq=reply['tick'] + 1, epoch=reply['epoch'])
        if live and run.current.get('paused'):
            await self.set({'paused': False}, 'before the first point: ', 'to play')
        self.log.info(f'{cfg.sim_node} reset at tick {reply["tick"]}; sweeping '
                      f'{len(run.plan)} points, {cfg.direction}, '
                      f'{run.plan[0][1]:g}..{max(f for _, f in run.plan):g} Hz, windows '
                      f'{cfg.settle_steps}/{cfg.average_steps} steps, ticks {ticks}'
                      + (', live' if live else ''))

    # ------------------------------------------------------------------ stepped
    def _change_for(self, call: Call) -> dict:
        want = {'mesh_frequency': call.f, 'steps_per_tick': call.steps, 'step_ticks': call.ticks}
        return {k: v for k, v in want.items() if self.run.current.get(k) != v}

    async def sweep(self) -> None:
        """
        Every point, one ~/step call after another.

        Pipelined: the parameter change of the next call goes out as soon as the first batch of
        the current one is in, so the sim (which serves one request at a time) applies it after
        the current call's ticks, at the next call's first tick; the batch checks would catch it
        otherwise. A finished point's row is computed and written while the sim runs the next.
        """
        run, cfg = self.run, self.run.cfg
        calls = step_calls(run.plan, cfg.settle_steps, cfg.average_steps)
        pre = None                            # (call index, change, future) sent ahead
        for k, call in enumerate(calls):
            label = call.label
            if call.first:
                self.arm('point_timeout')
                run.point_t0 = time.monotonic()
            if pre is not None and pre[0] == k:
                await self.set(pre[1], label, 'the next point', fut=pre[2])
                pre = None
            else:
                change = self._change_for(call)
                if change:
                    await self.set(change, label, 'the next point')
            self.sim.check_inbox_empty(run.stream.next_seq, label)
            expected = Expected(call.f, call.steps, run.rev_latest)
            fut = self.sim.call_async('step')
            self.emit_stash()                 # overlaps with the sim's ticks

            def send_next(k=k):
                nonlocal pre
                if k + 1 < len(calls):
                    change = self._change_for(calls[k + 1])
                    if change:
                        pre = (k + 1, change, self.send(change))
            try:
                last = await self._collect(call, expected, fut, label, send_next)
            except StepFault as exc:
                row = leading_columns(call.direction, call.point, call.f, run.teeth)
                if cfg.analysis is not None:
                    run.side.append(empty_side())
                self.emit(fault_row(row, str(exc), cfg.analysis is not None), call, None)
                raise SweepError(f'{label}numerical fault: {exc}') from None
            if call.last:
                run.point_walls.append(time.monotonic() - run.point_t0)
                run.stash = (call, [last])
        self.emit_stash()

    async def _collect(self, call: Call, expected: Expected, fut, label: str, on_first):
        """
        Wait for the answer of one ~/step call and its ``call.ticks`` batches.

        Return the last batch. ``on_first()`` runs once the first batch is in (the sim is then busy
        in this call's ticks).
        """
        got = 0
        last = None
        stream = self.run.stream

        def progressed():
            nonlocal got, last
            while self.sim.inbox:
                item = self.sim.pop_batch(label)
                h, s = item
                if got == 0 and stream.is_stale(h):
                    continue                 # published before the sweep's reset
                self._check(stream.check, h, s, expected, label)
                if got == 0:
                    self.run.rev_latest = expected.rev
                got += 1
                last = item
                if got == 1:
                    on_first()
                if got > call.ticks:
                    raise SweepError(f'{label}more batches than the {call.ticks} ticks stepped')
            if fut.done():
                r = fut.result()
                if not r.success:
                    reply = ifc.read_sim_reply(r.message)
                    if reply['status'] == ifc.REPLY_FAULT:
                        raise StepFault(reply['text'])
                    raise SweepError(f'{label}{self.run.cfg.sim_node}/step failed: '
                                     f'{reply["text"]}')
            return fut.done() and got == call.ticks

        await self.sim.until(progressed, f'{self.run.cfg.sim_node}/step', label)
        return last

    @staticmethod
    def _check(check, *args) -> None:
        try:
            check(*args)
        except StreamError as exc:
            raise SweepError(str(exc)) from None

    # ------------------------------------------------------------------ live
    async def sweep_live(self) -> None:
        """
        Every point on a playing sim.

        Set the speed, then measure from the first tick that runs with it (the ticks before it, at
        the previous speed, are dropped).
        """
        run, cfg = self.run, self.run.cfg
        n, tick = len(run.plan), run.tick_steps
        n_settle, n_avg = cfg.settle_steps // tick, cfg.average_steps // tick
        prev_rev = None
        for i, (direction, f) in enumerate(run.plan):
            call = Call(i, n, direction, float(f), tick, n_settle + n_avg, True, True)
            label = call.label
            self.arm('point_timeout')
            t0 = time.monotonic()
            if run.current.get('mesh_frequency') != call.f:
                await self.set({'mesh_frequency': call.f}, label, 'the next point')
            expected = Expected(call.f, tick, run.rev_latest)
            self.emit_stash()
            window = await self._collect_live(expected, prev_rev, n_settle, n_avg, label)
            prev_rev = expected.rev
            run.point_walls.append(time.monotonic() - t0)
            run.stash = (call, window)
        self.emit_stash()

    async def _collect_live(self, expected: Expected, prev_rev, n_settle: int, n_avg: int,
                            label: str) -> list:
        """
        Return the average window's batches.

        ``n_settle`` ticks after the first tick with the point's revision are discarded, the next
        ``n_avg`` kept; later ones stay queued.
        """
        got = 0
        window = []
        stream = self.run.stream

        def progressed():
            nonlocal got
            while self.sim.inbox:
                item = self.sim.pop_batch(label)
                h, s = item
                if got == 0 and stream.is_stale(h):
                    continue                 # published before the sweep's reset
                self._check(stream.check_stream, h, s, label)
                if got == 0 and expected.rev is not None \
                        and int(h[ifc.H_REVISION]) != expected.rev \
                        and int(h[ifc.H_REVISION]) == prev_rev:
                    continue                 # the previous speed, until the change lands
                self._check(stream.check_run, h, s, expected, label)
                if got == 0:
                    self.run.rev_latest = expected.rev
                got += 1
                if got > n_settle:
                    window.append(item)
                if got == n_settle + n_avg:
                    return True
            return False

        await self.sim.until(progressed, f'the ticks of {self.run.cfg.sim_node}', label)
        return window

    # ------------------------------------------------------------------ rows
    def emit_stash(self, publish: bool = True) -> None:
        """Compute, write and publish the row of the point whose batches are all in."""
        if self.run.stash is None:
            return
        call, batches = self.run.stash
        self.run.stash = None
        row, end_time = point_row(call.direction, call.point, call.f, self.run.teeth, batches)
        if self.run.cfg.analysis is not None:
            cols, side = analyse_batches(self.run.model, batches, self.run.cfg.analysis)
            row.update(cols)
            self.run.side.append(side)
        self.emit(row, call, end_time, publish)
