"""
The flow map of the gear pair over one forcing period, on the rig's own compiled kernel.

A periodic orbit is a fixed point of this map. The map integrates with ``kernel.advance`` on a
copy of the packed parameter vector whose ``P_DT`` is ``T/N``, so that a forcing period is a
whole number N of steps (``T`` is rarely a whole number of the sweep's ``dt``). There is no second
integrator: whatever the kernel does at a backlash edge or a clutch switch, the map does too.

The map acts on the *reduced* coordinates ``z``: the coordinates the dynamics depend on. In NC
and CO the gear train has a free rigid-body rotation; its angle and rate are left out of ``z``
(:class:`Chart`), see ``docs/model.md``, "Periodic orbits: coordinates and the free rotation".
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..model import kernel as K
from ..model.gear_pair import pack
from ..model.gear_pair import validate
from ..model.params import BY_NAME, ParameterError

#: Finite-difference perturbations (note on the rig's orbits): 1e-10 m on a length along the
#: line of action, 1e-6 m/s on its rate. Angles get these divided by their base radius.
FD_LENGTH_M = 1e-10
FD_RATE_M_S = 1e-6


class OrbitFault(RuntimeError):
    """The kernel refused a step (a DTE or velocity fault): a numerical fault, not a stop."""


def forcing_mesh_cycles(values: Mapping[str, Any]) -> int:
    """
    Mesh cycles in one forcing period: 1 without excitation, Z / gcd(Z, p) with it.

    The stiffness repeats every mesh cycle and the excitation every Z/p mesh cycles, so both
    repeat together after the least common multiple, Z / gcd(Z, p) mesh cycles.
    """
    if values['excitation'] == 'none':
        return 1
    z = int(values['gear1_teeth'])
    return z // math.gcd(z, int(values['excitation_order']))


def forcing_period(values: Mapping[str, Any], mesh_frequency: float | None = None) -> float:
    """
    Return the forcing period T in s.

    T is 1/fm, or Z / (gcd(Z, p) fm) with excitation of order p.
    """
    fm = values['mesh_frequency'] if mesh_frequency is None else mesh_frequency
    return forcing_mesh_cycles(values) / fm


class Chart:
    """
    Linear change of the kernel's angles (θ1, θ2, θo) to coordinates c = C·θ, and back.

    The same matrix maps the rates. Per configuration the rows of C are:

    * NC: DTE x = r1θ1 - r2θ2; the free angle ρ; the lumped-load constraint θo - θ2 (held 0).
    * CI: θ1; θ2; θo - θ2 (held 0). The clutch ties gear 1 to the prescribed driver.
    * CO: x; the output clutch's relative angle u = θ2 - θo; the free angle ρ.
    * CB: θ1; θ2; θo. Both clutches tie the train to the driver; nothing is free.

    ρ is the momentum-weighted rigid angle (Σ J_k θ_k / r_k) / M with M = Σ J_k / r_k². Its
    acceleration is (Ti/r1 - To/r2 + ripple)/M whatever the mesh and clutch forces, so it is
    decoupled from the dynamic coordinates in both directions.
    """

    def __init__(self, p: np.ndarray, config: str, fd_factor: float = 1.0):
        r1, r2 = p[K.P_R1], p[K.P_R2]
        j1, j2, jo = p[K.P_J1], p[K.P_J2], p[K.P_JO]
        self.config = config
        dte = [r1, -r2, 0.0]
        if config == 'NC':
            m = j1 / r1 ** 2 + j2 / r2 ** 2          # J2 already carries the lumped load
            rho = [j1 / r1 / m, j2 / r2 / m, 0.0]
            rows = [dte, rho, [0.0, -1.0, 1.0]]
            self.dynamic, self.free = [0], 1
            self.names = ('dte', 'dte_rate')
            scale = [FD_LENGTH_M]
        elif config == 'CI':
            rows = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 1.0]]
            self.dynamic, self.free = [0, 1], None
            self.names = ('theta1', 'theta2', 'omega1', 'omega2')
            scale = [FD_LENGTH_M / r1, FD_LENGTH_M / r2]
        elif config == 'CO':
            m = j1 / r1 ** 2 + (j2 + jo) / r2 ** 2
            rho = [j1 / r1 / m, j2 / r2 / m, jo / r2 / m]
            rows = [dte, [0.0, 1.0, -1.0], rho]
            self.dynamic, self.free = [0, 1], 2
            self.names = ('dte', 'clutch_out_windup', 'dte_rate', 'clutch_out_windup_rate')
            scale = [FD_LENGTH_M, FD_LENGTH_M / r2]
        elif config == 'CB':
            rows = np.eye(3).tolist()
            self.dynamic, self.free = [0, 1, 2], None
            self.names = ('theta1', 'theta2', 'theta_o', 'omega1', 'omega2', 'omega_o')
            scale = [FD_LENGTH_M / r1, FD_LENGTH_M / r2, FD_LENGTH_M / r2]
        else:
            raise ParameterError('clutch_config', f'{config!r} is not one of NC, CI, CO, CB')
        self.c = np.array(rows, dtype=float)
        self.c_inv = np.linalg.inv(self.c)
        # FD steps: a length or angle per position, the same scaled by rate/length per rate
        # fd_factor > 1 for a force that jumps (see docs/orbits.md, "Saltation"): the
        # fixed-step map is then a fine staircase, and the difference must span many treads
        self.fd_scale = fd_factor * np.array(scale + [s * FD_RATE_M_S / FD_LENGTH_M
                                                      for s in scale])
        self.free_fd_scale = fd_factor * FD_LENGTH_M / r1

    @property
    def dim(self) -> int:
        return 2 * len(self.dynamic)

    @property
    def has_free_rotation(self) -> bool:
        return self.free is not None

    def to_state(self, z: np.ndarray, rigid: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """Kernel state from reduced coordinates; constraints held at 0, free angle/rate given."""
        n = len(self.dynamic)
        cq = np.zeros(3)
        cw = np.zeros(3)
        cq[self.dynamic] = z[:n]
        cw[self.dynamic] = z[n:]
        if self.free is not None:
            cq[self.free], cw[self.free] = rigid
        y = np.empty(6)
        y[:3] = self.c_inv @ cq
        y[3:] = self.c_inv @ cw
        return y

    def reduce(self, y: np.ndarray) -> np.ndarray:
        cq = self.c @ y[:3]
        cw = self.c @ y[3:]
        return np.concatenate([cq[self.dynamic], cw[self.dynamic]])

    def rigid(self, y: np.ndarray) -> tuple[float, float]:
        """(free angle, free rate) of a kernel state; (0, 0) without a free rotation."""
        if self.free is None:
            return 0.0, 0.0
        return float(self.c[self.free] @ y[:3]), float(self.c[self.free] @ y[3:])


#: Float parameters that have no meaning for continuation: dt only picks the ODTE's sampling
#: step (the flow map uses T/N), the ramp never acts on a fixed speed, the fault limits are
#: guards rather than physics.
NOT_CONTINUABLE = {
    'dt': 'only sets the sampling step of ODTE; the orbit is integrated at T/N',
    'speed_ramp_rate': 'has no effect on a periodic orbit at a fixed speed',
    'fault_dte_limit': 'is a numerical guard, not a model quantity',
    'fault_velocity_limit': 'is a numerical guard, not a model quantity',
}


def check_continuation_parameter(name: str) -> None:
    """Refuse a parameter that cannot be a continuation parameter (ParameterError on it)."""
    p = BY_NAME.get(name)
    if p is None:
        raise ParameterError(name, 'unknown parameter')
    if p.group != 'model':
        raise ParameterError(name, 'is a sim_node setting, not a model parameter')
    if p.type is not float:
        raise ParameterError(name, f'is a {p.type.__name__} parameter; continuation needs a '
                                   'real-valued (float) one')
    if name in NOT_CONTINUABLE:
        raise ParameterError(name, NOT_CONTINUABLE[name])


@dataclass
class FlowResult:
    """End state of one flow, plus (when recorded) the DTE samples and the kernel's sums."""

    z: np.ndarray
    y_end: np.ndarray
    dte: np.ndarray | None = None
    acc: np.ndarray | None = None


class FlowMap:
    """
    z -> z(n T) for the model at parameter value λ, on ``steps`` fixed steps per period.

    ``values`` is a complete validated value set; ``parameter`` the name varied (``
    mesh_frequency`` or any float model parameter). ``phase`` is the mesh phase (cycles) of the
    Poincaré section where every orbit starts. The step count is fixed for the whole branch, so
    the map varies smoothly with λ.
    """

    def __init__(self, values: Mapping[str, Any], parameter: str, steps_per_period: int,
                 period_multiple: int = 1, phase: float = 0.0, fd_factor: float = 1.0):
        self.values = dict(values)
        self.parameter = parameter
        self.steps_per_period = int(steps_per_period)
        self.period_multiple = int(period_multiple)
        self.phase = float(phase)
        self.mesh_cycles = forcing_mesh_cycles(self.values)
        self._p_base = pack(self.values)
        self.chart = Chart(self._p_base, self.values['clutch_config'], fd_factor)
        self.fd_factor = float(fd_factor)
        # λ, λ - δ, λ + δ of one linearisation: multiple shooting alternates between them
        self._cache: dict[float, np.ndarray] = {}

    def with_period_multiple(self, n: int) -> 'FlowMap':
        return FlowMap(self.values, self.parameter, self.steps_per_period, n, self.phase,
                       self.fd_factor)

    @property
    def steps(self) -> int:
        return self.steps_per_period * self.period_multiple

    def mesh_frequency(self, lam: float) -> float:
        return lam if self.parameter == 'mesh_frequency' else self.values['mesh_frequency']

    def period(self, lam: float) -> float:
        """Return n T at λ, in s."""
        return self.period_multiple * self.mesh_cycles / self.mesh_frequency(lam)

    def values_at(self, lam: float) -> dict:
        out = dict(self.values)
        out[self.parameter] = float(lam)
        return out

    def packed(self, lam: float) -> np.ndarray:
        """
        Return the kernel vector at λ with P_DT = T/N.

        It is range-checked, not re-validated for dt.
        """
        hit = self._cache.get(lam)
        if hit is not None:
            return hit
        if self.parameter == 'mesh_frequency':
            if not lam > 0.0:
                raise ParameterError('mesh_frequency', f'{lam} must be > 0 Hz')
            p = self._p_base.copy()
        else:
            BY_NAME[self.parameter].check(float(lam))
            p = pack(self.values_at(lam))
        fm = self.mesh_frequency(lam)
        p[K.P_DT] = self.mesh_cycles / fm / self.steps_per_period
        if len(self._cache) >= 4:
            self._cache.pop(next(iter(self._cache)))
        self._cache[lam] = p
        return p

    def flow(self, z: np.ndarray, lam: float, record: bool = False,
             rigid: tuple[float, float] = (0.0, 0.0), periods: int | None = None) -> FlowResult:
        """Integrate from reduced state z at the section over ``periods`` (default n) periods."""
        n = self.steps_per_period * (self.period_multiple if periods is None else periods)
        return self.segment(z, lam, self.phase, n, record, rigid)

    def segment(self, z: np.ndarray, lam: float, phase: float, steps: int,
                record: bool = False, rigid: tuple[float, float] = (0.0, 0.0)) -> FlowResult:
        """
        Integrate ``steps`` steps of T/N from reduced state z at mesh phase ``phase``.

        A piece of the period map, for multiple shooting (``segments.Segments``): the step is
        the period map's own, so the pieces compose to the map exactly.
        """
        p = self.packed(lam)
        fm = self.mesh_frequency(lam)
        y = self.chart.to_state(np.asarray(z, dtype=float), rigid)
        clock = np.array([phase, fm, fm, 0.0])
        n = int(steps)
        acc = np.zeros(K.A_SIZE)
        K.init_accumulator(y, clock, p, acc)
        dte = np.empty(n) if record else np.empty(0)
        status, done = K.advance(y, clock, p, n, dte, acc)
        if status != K.STATUS_OK:
            what = 'DTE' if status == K.STATUS_DTE_FAULT else 'velocity'
            raise OrbitFault(f'{what} fault at step {done} of {n} at {self.parameter} = {lam!r}')
        return FlowResult(self.chart.reduce(y), y, dte if record else None,
                          acc if record else None)

    def state_on_section(self, y: np.ndarray, clock_phase: float) -> np.ndarray:
        """Reduced coordinates of a kernel state, refusing one taken at another phase."""
        cyc = self.mesh_cycles
        d = (clock_phase - self.phase) % cyc
        if min(d, cyc - d) > 1e-9:
            raise ValueError(f'state at mesh phase {clock_phase} is not on the section '
                             f'(phase {self.phase} mod {cyc})')
        return self.chart.reduce(y)


def validated_values(values: Mapping[str, Any]) -> dict:
    """
    Return the full checked value set (``gear_pair.validate``).

    This is the value set every entry point takes.
    """
    return validate(values)
