"""
sim_node's messages, built from the rig's state.

The dte_batch (and the dte_bundle that gathers batches), the four state topics and
/diagnostics. Layouts and names are in :mod:`gear_rig_sim.common.interface`.
"""
from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ..common import interface as ifc
from ..model import kernel as K
from ..model.gear_pair import GearPair, coarse_step_warning
from ..model.rig import Rig, Tick

HARDWARE_ID = 'gear_rig_sim'
CONTACT = {1.0: 'in contact', 0.0: 'separated', -1.0: 'back-side contact'}


def stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def dte_batch_message(*, sequence: int, first_step: int, first_ns: int, dt: float, tick: Tick,
                      revision: int, half_backlash: float, acc: np.ndarray, epoch: int,
                      rig: Rig, dte: np.ndarray) -> Float64MultiArray:
    """One tick's lossless batch: the header (``interface.H_*``), then every step's DTE."""
    n = tick.steps
    head = np.empty(ifc.DTE_HEADER_SIZE)
    head[ifc.H_SEQUENCE] = sequence
    head[ifc.H_FIRST_STEP] = first_step
    head[ifc.H_FIRST_TIME] = first_ns * 1e-9
    head[ifc.H_DT] = dt
    head[ifc.H_MESH_FREQUENCY] = tick.mesh_frequency_start
    head[ifc.H_REVISION] = revision
    head[ifc.H_DTE_BEFORE] = tick.dte_before
    head[ifc.H_HALF_BACKLASH] = half_backlash
    head[ifc.H_CLUTCH_IN_DISENGAGED] = acc[K.A_IN_DISENGAGED]
    head[ifc.H_CLUTCH_OUT_DISENGAGED] = acc[K.A_OUT_DISENGAGED]
    head[ifc.H_CLUTCH_IN_EVENTS] = acc[K.A_IN_EVENTS]
    head[ifc.H_CLUTCH_OUT_EVENTS] = acc[K.A_OUT_EVENTS]
    head[ifc.H_SUM_THETA1] = acc[K.A_SUM_THETA1]
    head[ifc.H_SUM_THETA2] = acc[K.A_SUM_THETA2]
    head[ifc.H_EPOCH] = epoch
    head[ifc.H_MESH_FREQUENCY_END] = tick.mesh_frequency_end
    # the state the tick ended in: a client can continue or analyse from it exactly
    head[ifc.H_END_STATE:ifc.H_END_STATE + 6] = rig.y
    head[ifc.H_END_CLOCK:ifc.H_END_CLOCK + 4] = rig.clock
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='dte_m', size=n, stride=n)]
    msg.layout.data_offset = ifc.DTE_HEADER_SIZE
    data = array.array('d')
    data.frombytes(head.tobytes())
    data.frombytes(dte[:n].tobytes())
    msg.data = data
    return msg


class DteBundle:
    """
    ``dte_batch`` messages gathered into one ``dte_bundle`` (the layout is in ``interface``).

    :meth:`add` keeps a batch's data; :meth:`due` says when the gathered ones must go: the first
    of them waited BUNDLE_PERIOD of wall time, or the bundle is full. :meth:`take` returns the
    message and starts the next bundle.
    """

    def __init__(self):
        self._parts: list = []
        self._values = 0
        self._since = 0.0

    def __len__(self) -> int:
        return len(self._parts)

    def add(self, batch: Float64MultiArray, now: float) -> None:
        if not self._parts:
            self._since = now
        self._parts.append(batch.data)
        self._values += len(batch.data)

    def due(self, now: float) -> bool:
        return bool(self._parts) and (
            now - self._since >= ifc.BUNDLE_PERIOD or len(self._parts) >= ifc.BUNDLE_MAX_BATCHES
            or self._values >= ifc.BUNDLE_MAX_VALUES)

    def take(self) -> Float64MultiArray | None:
        """Return the bundle of the batches added since the last call (None if there are none)."""
        if not self._parts:
            return None
        parts, self._parts, self._values = self._parts, [], 0
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label='dte_batch', size=len(d), stride=len(d))
                          for d in parts]
        msg.layout.data_offset = 0
        data = array.array('d')
        for d in parts:
            data.extend(d)
        msg.data = data
        return msg


def state_messages(o: np.ndarray, model: GearPair, ns: int):
    """joint_states, mesh_state, clutch_states and clutch_engaged from an observation."""
    now = stamp(ns)
    js = JointState()
    js.header.stamp = now
    js.name = list(ifc.JOINT_NAMES)
    js.position = [o[K.O_THETA_I], o[K.O_THETA1], o[K.O_THETA2], o[K.O_THETA_O]]
    js.velocity = [o[K.O_OMEGA_I], o[K.O_OMEGA1], o[K.O_OMEGA2], o[K.O_OMEGA_O]]
    js.effort = [o[K.O_DRIVER_TORQUE], model.values['gear1_base_radius'] * o[K.O_MESH_FORCE],
                 model.values['gear2_base_radius'] * o[K.O_MESH_FORCE], o[K.O_LOAD_TORQUE]]
    mesh = JointState()
    mesh.header.stamp = now
    mesh.name = list(ifc.MESH_NAMES)
    touching = o[K.O_CONTACT] != 0.0
    mesh.position = [o[K.O_DTE], o[K.O_MESH_DEFLECTION]]
    mesh.velocity = [o[K.O_DTE_RATE], o[K.O_DTE_RATE] if touching else 0.0]
    mesh.effort = [o[K.O_MESH_FORCE], o[K.O_MESH_STIFFNESS] * o[K.O_MESH_DEFLECTION]]
    names, windup, slip, torque, engaged = [], [], [], [], []
    if model.clutch_in:
        names.append('clutch_in')
        windup.append(o[K.O_CLUTCH_IN_WINDUP])
        slip.append(o[K.O_OMEGA_I] - o[K.O_OMEGA1])
        torque.append(o[K.O_CLUTCH_IN_TORQUE])
        engaged.append(o[K.O_CLUTCH_IN_ENGAGED])
    if model.clutch_out:
        names.append('clutch_out')
        windup.append(o[K.O_CLUTCH_OUT_WINDUP])
        slip.append(o[K.O_OMEGA2] - o[K.O_OMEGA_O])
        torque.append(o[K.O_CLUTCH_OUT_TORQUE])
        engaged.append(o[K.O_CLUTCH_OUT_ENGAGED])
    cs = JointState()
    cs.header.stamp = now
    cs.name = names
    cs.position = windup
    cs.velocity = slip
    cs.effort = torque
    ce = JointState()
    ce.header.stamp = now
    ce.name = list(names)
    ce.position = engaged
    return js, mesh, cs, ce


@dataclass
class SimStatus:
    """What /diagnostics reports about the sim, taken once per diagnostics period."""

    name: str
    state: str
    fault: str | None
    name_clash: str
    sim_ns: int
    tick: int
    steps: int
    tick_seconds: float
    revision: int
    last_change_tick: int
    epoch: int
    reinit_reason: str
    clock: np.ndarray
    values: dict
    obs: np.ndarray
    model: GearPair
    window: dict
    achieved_rtf: float
    overruns_total: int


def _kv(pairs):
    return [KeyValue(key=k, value=str(x)) for k, x in pairs]


def diagnostics_message(s: SimStatus) -> DiagnosticArray:
    """Return the five statuses: simulation, timing, mesh, clutches, numerical health."""
    w, v, name = s.window, s.values, s.name
    steps = max(w['steps'], 1)
    fm = s.clock[K.C_FM]
    contact = CONTACT[float(s.obs[K.O_CONTACT])]
    sim = DiagnosticStatus(
        level=(DiagnosticStatus.ERROR if s.fault else
               DiagnosticStatus.WARN if s.name_clash else DiagnosticStatus.OK),
        name=f'{name}: simulation', hardware_id=HARDWARE_ID,
        message=(f'fault: {s.fault}' if s.fault else
                 f'{s.state}; {s.name_clash}' if s.name_clash else s.state),
        values=_kv([('state', s.state), ('sim_time_s', f'{s.sim_ns * 1e-9:.6f}'),
                    ('tick', s.tick), ('steps', s.steps),
                    ('tick_length_s', f'{s.tick_seconds:g}'),
                    ('parameter_revision', s.revision),
                    ('last_change_tick', s.last_change_tick), ('epoch', s.epoch),
                    ('last_reinit', s.reinit_reason),
                    ('mesh_frequency_hz', f'{fm:.6g}'),
                    ('mesh_frequency_target_hz', f'{s.clock[K.C_FM_TARGET]:.6g}'),
                    ('shaft_speed_rpm', f'{60 * fm / v["gear1_teeth"]:.6g}'),
                    ('clutch_config', v['clutch_config']),
                    ('excitation', v['excitation'])]))
    timing_warn = v['real_time_factor'] > 0 and w['overruns'] > 0
    timing = DiagnosticStatus(
        level=DiagnosticStatus.WARN if timing_warn else DiagnosticStatus.OK,
        name=f'{name}: timing', hardware_id=HARDWARE_ID,
        message=f'{w["overruns"]} tick overruns' if timing_warn else 'on time',
        values=_kv([('real_time_factor_target', v['real_time_factor']),
                    ('real_time_factor_achieved', f'{s.achieved_rtf:.4g}'),
                    ('ticks_in_window', w['ticks']),
                    ('tick_overruns_window', w['overruns']),
                    ('tick_overruns_total', s.overruns_total)]))
    mesh = DiagnosticStatus(
        level=DiagnosticStatus.OK, name=f'{name}: mesh', hardware_id=HARDWARE_ID,
        message=contact,
        values=_kv([('contact_regime', contact),
                    ('separation_fraction_window', f'{w["separated"] / steps:.4g}'),
                    ('backside_contact_fraction_window', f'{w["backside"] / steps:.4g}'),
                    ('dte_m', f'{s.obs[K.O_DTE]:.6e}')]))
    # only the clutches the configuration has: an NC rig reports none engaged or not
    present = [(side, events, flag) for side, events, flag, here in (
        ('in', w['in_events'], K.O_CLUTCH_IN_ENGAGED, s.model.clutch_in),
        ('out', w['out_events'], K.O_CLUTCH_OUT_ENGAGED, s.model.clutch_out)) if here]
    clutches = DiagnosticStatus(
        level=DiagnosticStatus.OK, name=f'{name}: clutches', hardware_id=HARDWARE_ID,
        message=(f'{int(sum(e for _, e, _ in present))} slip events in window' if present
                 else 'no one-way clutch (NC)'),
        values=_kv([(f'clutch_{c}_slip_events_window', int(e)) for c, e, _ in present]
                   + [(f'clutch_{c}_engaged', bool(s.obs[f])) for c, _, f in present]))
    coarse = coarse_step_warning(fm, v['dt'])
    numerics = DiagnosticStatus(
        level=(DiagnosticStatus.ERROR if s.fault else
               DiagnosticStatus.WARN if coarse else DiagnosticStatus.OK),
        name=f'{name}: numerical health', hardware_id=HARDWARE_ID,
        message=s.fault or coarse or 'finite and within limits',
        values=_kv([('fault', s.fault or ''), ('integrator', v['integrator']),
                    ('dt_s', f'{v["dt"]:g}')]))
    arr = DiagnosticArray()
    arr.header.stamp = stamp(s.sim_ns)
    arr.status = [sim, timing, mesh, clutches, numerics]
    return arr
