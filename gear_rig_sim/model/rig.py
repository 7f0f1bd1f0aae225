"""
A gear pair with its state and clock: the one thing that sweeps, nodes and orbits advance.

:class:`Rig` owns a tick: :meth:`Rig.advance` runs ``n`` kernel steps and, on a numerical fault,
rolls the state and clock back to where the call started, so a caller never sees (or publishes)
a half-run tick. :meth:`Rig.reinitialise` puts it back to static equilibrium. Nothing here
imports ROS.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernel as K
from .gear_pair import GearPair
from .metrics import WindowStats, from_accumulator, new_accumulator

FAULT_TEXT = {K.STATUS_DTE_FAULT: 'DTE beyond fault_dte_limit or not finite',
              K.STATUS_VELOCITY_FAULT: 'a velocity beyond fault_velocity_limit or not finite'}


class NumericalFault(RuntimeError):
    """
    The state left its sane bounds; the run cannot go on.

    ``status`` is the kernel's status code, ``step`` the global step count at the last good
    state, and ``steps_done`` how many steps of the failed call had run before the fault.
    """

    def __init__(self, status: int, step: int, steps_done: int = 0):
        self.status = status
        self.step = step
        self.steps_done = steps_done
        super().__init__(fault_reason(status, step))


def fault_reason(status: int, step: int) -> str:
    """Return the one sentence that describes a kernel fault status at a global step."""
    return f'{FAULT_TEXT.get(status, f"status {status}")} at step {int(step)}'


@dataclass(frozen=True)
class Tick:
    """What one committed :meth:`Rig.advance` call ran."""

    steps: int
    dte_before: float           # DTE at the start of the tick [m]
    mesh_frequency_start: float   # [Hz]
    mesh_frequency_end: float     # [Hz]


class Rig:
    """A model with its state and clock."""

    def __init__(self, model: GearPair, mesh_frequency: float | None = None):
        self.model = model
        self.y = model.static_equilibrium()
        self.clock = model.new_clock(mesh_frequency)
        self._scratch = new_accumulator()

    @property
    def mesh_frequency(self) -> float:
        return float(self.clock[K.C_FM])

    @property
    def step_count(self) -> int:
        return int(self.clock[K.C_STEP])

    def set_mesh_frequency(self, f: float, ramp: bool = False) -> None:
        self.clock[K.C_FM_TARGET] = f
        if not ramp:
            self.clock[K.C_FM] = f

    def reinitialise(self, mesh_frequency: float | None = None) -> None:
        """
        Go back to static equilibrium at mesh phase 0.

        The step count runs on (logs stay in order).
        """
        f = self.model.values['mesh_frequency'] if mesh_frequency is None else mesh_frequency
        self.y[:] = self.model.static_equilibrium(0.0)
        self.clock[:] = [0.0, f, f, self.clock[K.C_STEP]]

    def advance(self, steps: int, dte_out: np.ndarray | None = None,
                acc: np.ndarray | None = None) -> Tick:
        """
        Run ``steps`` steps as one tick; ``acc`` (if given) is started afresh for it.

        On a fault nothing of the call is committed: the state and clock are rolled back to
        the call's start and :class:`NumericalFault` is raised.
        """
        if acc is None:
            acc = self._scratch
        K.init_accumulator(self.y, self.clock, self.model.p, acc)
        return self._advance(steps, dte_out, acc)

    def run(self, steps: int, dte_out: np.ndarray | None = None,
            acc: np.ndarray | None = None) -> Tick:
        """Like :meth:`advance`, but a given ``acc`` goes on accumulating (a window over calls)."""
        if acc is None:
            acc = self._scratch
            K.init_accumulator(self.y, self.clock, self.model.p, acc)
        return self._advance(steps, dte_out, acc)

    def measure(self, steps: int, dte_out: np.ndarray | None = None) -> WindowStats:
        """Window statistics over the next ``steps`` steps (the DTE samples into ``dte_out``)."""
        acc = new_accumulator()
        self.advance(steps, dte_out, acc)
        return from_accumulator(acc)

    def _advance(self, steps, dte_out, acc) -> Tick:
        y0, c0 = self.y.copy(), self.clock.copy()
        dte_before = float(acc[K.A_LAST_DTE])
        out = np.empty(0) if dte_out is None else dte_out
        status, done = K.advance(self.y, self.clock, self.model.p, steps, out, acc)
        if status != K.STATUS_OK:
            self.y[:] = y0
            self.clock[:] = c0
            raise NumericalFault(status, int(c0[K.C_STEP]) + done, done)
        return Tick(steps, dte_before, float(c0[K.C_FM]), float(self.clock[K.C_FM]))
