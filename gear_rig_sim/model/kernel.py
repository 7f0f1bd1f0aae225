"""
The rig's one integrator kernel: fixed-step DP5 / RK4 over the gear pair's equations, compiled.

State ``y`` (float64[6]), each a vibration about the nominal rigid-body rotation:
``[theta1, theta2, theta_o, omega1, omega2, omega_o]`` in rad and rad/s. ``theta_o`` is the load;
without an output clutch the load is lumped with gear 2 and ``theta_o`` tracks ``theta2``.
Without an input clutch the driver is lumped with gear 1, so the driver angle is ``theta1``; with
one, the driver is prescribed, ``theta_i = Theta_i sin(p*omega*t)``.

Clock ``clock`` (float64[4]): ``[mesh_phase (cycles, wrapped at gear1_teeth), mesh_frequency (Hz),
mesh_frequency_target (Hz), step_count]``. The phase is integrated, so k(t) and the excitation stay
continuous when the speed changes.

Parameter vector ``p`` (float64[P_SIZE]) is packed by :mod:`gear_rig_sim.model.gear_pair`; the
indices are the ``P_*`` constants below. Statistics accumulate in ``acc`` (``A_*`` indices), so a
window's ODTE and contact/clutch fractions need no second pass. Nothing here imports ROS.
"""
import math

import numpy as np
from numba import njit

# --- parameter vector layout ---
P_R1, P_R2, P_J1, P_J2, P_JO, P_HALF_B, P_K0, P_C, P_DAMP_GAP = range(9)
P_KC, P_CC1, P_CC2, P_CLAMP, P_TI, P_TO, P_CLUTCH_IN, P_CLUTCH_OUT = range(9, 17)
P_THETA_I, P_THETA_O, P_TEETH, P_ORDER, P_DT, P_METHOD, P_RAMP = range(17, 24)
P_DTE_LIMIT, P_VEL_LIMIT, P_NHARM = range(24, 27)
P_HARM = 27                      # A_r at P_HARM + r, B_r at P_HARM + MAX_HARMONICS + r
MAX_HARMONICS = 20
P_SIZE = P_HARM + 2 * MAX_HARMONICS

METHOD_DP5, METHOD_RK4 = 0, 1

# --- clock layout ---
C_PHASE, C_FM, C_FM_TARGET, C_STEP = range(4)

# --- statistics accumulator layout ---
(A_N, A_SUM_DDTE2, A_SUM_DTE, A_SUM_DTE2, A_MIN, A_MAX, A_BACKSIDE, A_SEPARATED,
 A_IN_DISENGAGED, A_OUT_DISENGAGED, A_IN_EVENTS, A_OUT_EVENTS, A_LAST_DTE, A_LAST_IN,
 A_LAST_OUT, A_SUM_THETA1, A_SUM_THETA2, A_REF) = range(18)
A_SIZE = 18

# --- observation layout (what the nodes publish) ---
(O_THETA_I, O_THETA1, O_THETA2, O_THETA_O, O_OMEGA_I, O_OMEGA1, O_OMEGA2, O_OMEGA_O, O_DTE,
 O_DTE_RATE, O_MESH_DEFLECTION, O_MESH_FORCE, O_MESH_STIFFNESS, O_CLUTCH_IN_TORQUE,
 O_CLUTCH_OUT_TORQUE, O_CLUTCH_IN_WINDUP, O_CLUTCH_OUT_WINDUP, O_CLUTCH_IN_ENGAGED,
 O_CLUTCH_OUT_ENGAGED, O_DRIVER_TORQUE, O_LOAD_TORQUE, O_CONTACT) = range(22)
O_SIZE = 22

STATUS_OK, STATUS_DTE_FAULT, STATUS_VELOCITY_FAULT = 0, 1, 2

TWO_PI = 2.0 * math.pi

# Dormand-Prince 5(4) coefficients; the 5th-order solution is propagated.
A21 = 1 / 5
A31, A32 = 3 / 40, 9 / 40
A41, A42, A43 = 44 / 45, -56 / 15, 32 / 9
A51, A52, A53, A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
A61, A62, A63, A64, A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
B1, B3, B4, B5, B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
C2, C3, C4, C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9


@njit(cache=True, inline='always')
def stiffness_at(cm, sm, p):
    """K(t) from its Fourier terms, given cos and sin of the mesh angle 2*pi*phase."""
    k = p[P_K0]
    cr = cm
    sr = sm
    for r in range(int(p[P_NHARM])):
        k += p[P_HARM + r] * cr + p[P_HARM + MAX_HARMONICS + r] * sr
        cr, sr = cr * cm - sr * sm, sr * cm + cr * sm
    return k


@njit(cache=True)
def mesh_stiffness(phase, p):
    """K(t); ``phase`` in mesh cycles."""
    th = TWO_PI * phase
    return stiffness_at(math.cos(th), math.sin(th), p)


@njit(cache=True, inline='always')
def excitation_angle(phase, p):
    return TWO_PI * p[P_ORDER] * phase / p[P_TEETH]


@njit(cache=True, inline='always')
def clutch_torque(rel, rel_rate, kc, cc, clamp):
    """Eq. (2): engaged iff the relative angle is positive."""
    if rel > 0.0:
        t = kc * rel + cc * rel_rate
        if clamp and t < 0.0:
            t = 0.0
        return t
    return 0.0


@njit(cache=True, inline='always')
def mesh_force(q1, q2, w1, w2, k, p):
    """
    Eq. (5) and the mesh force: ``(dte, dte_rate, beta, contact, force)``.

    ``contact`` is 1 on the drive side, -1 on the back side, 0 with the teeth apart.
    """
    b = p[P_HALF_B]
    dte = p[P_R1] * q1 - p[P_R2] * q2
    ddte = p[P_R1] * w1 - p[P_R2] * w2
    if dte > b:
        beta = dte - b
        contact = 1.0
        force = k * beta + p[P_C] * ddte
    elif dte < -b:
        beta = dte + b
        contact = -1.0
        force = k * beta + p[P_C] * ddte
    else:
        beta = 0.0
        contact = 0.0
        force = p[P_C] * ddte if p[P_DAMP_GAP] > 0.5 else 0.0
    return dte, ddte, beta, contact, force


@njit(cache=True, inline='always')
def rhs(q1, q2, qo, w1, w2, wo, cm, sm, ce, se, w_exc, p):
    """
    Time derivative of the state.

    ``cm, sm`` are cos and sin of the mesh angle, ``ce, se`` of the excitation angle, and
    ``w_exc`` the excitation frequency p*omega (rad/s), all at the stage time.
    """
    r1 = p[P_R1]
    r2 = p[P_R2]
    _, _, _, _, force = mesh_force(q1, q2, w1, w2, stiffness_at(cm, sm, p), p)
    ripple = w_exc * w_exc * se        # a free inertia moved by Theta*sin needs -J*Theta*ripple

    clamp = p[P_CLAMP] > 0.5
    if p[P_CLUTCH_IN] > 0.5:
        qi = p[P_THETA_I] * se
        wi = p[P_THETA_I] * w_exc * ce
        tc1 = clutch_torque(qi - q1, wi - w1, p[P_KC], p[P_CC1], clamp)
        a1 = (tc1 - r1 * force) / p[P_J1]
    else:
        a1 = (p[P_TI] - r1 * force) / p[P_J1] - p[P_THETA_I] * ripple

    if p[P_CLUTCH_OUT] > 0.5:
        tc2 = clutch_torque(q2 - qo, w2 - wo, p[P_KC], p[P_CC2], clamp)
        a2 = (r2 * force - tc2) / p[P_J2]
        ao = (tc2 - p[P_TO]) / p[P_JO] - p[P_THETA_O] * ripple
    else:
        a2 = (r2 * force - p[P_TO]) / p[P_J2] - p[P_THETA_O] * ripple
        ao = a2
    return w1, w2, wo, a1, a2, ao


DP5_C = np.array([0.0, C2, C3, C4, C5, 1.0])
RK4_C = np.array([0.0, 0.5, 0.5, 1.0])


@njit(cache=True)
def stage_rotations(fm, dt, p, rot):
    """
    Cos/sin of the mesh and excitation angle advance to each stage time, for this fm*dt.

    Rotating the step's base angle by these replaces a sin and cos per stage and term.
    """
    cs = RK4_C if p[P_METHOD] > 0.5 else DP5_C
    s = fm * dt
    k = TWO_PI * p[P_ORDER] / p[P_TEETH]
    for j in range(cs.shape[0]):
        rot[4 * j] = math.cos(TWO_PI * cs[j] * s)
        rot[4 * j + 1] = math.sin(TWO_PI * cs[j] * s)
        rot[4 * j + 2] = math.cos(k * cs[j] * s)
        rot[4 * j + 3] = math.sin(k * cs[j] * s)


@njit(cache=True, inline='always')
def _rot(cm, sm, ce, se, rot, j):
    a, b, c, d = rot[4 * j], rot[4 * j + 1], rot[4 * j + 2], rot[4 * j + 3]
    return cm * a - sm * b, sm * a + cm * b, ce * c - se * d, se * c + ce * d


@njit(cache=True)
def step_dp5(y, cm, sm, ce, se, w_exc, rot, dt, p):
    q1, q2, qo, w1, w2, wo = y[0], y[1], y[2], y[3], y[4], y[5]
    h = dt
    k1 = rhs(q1, q2, qo, w1, w2, wo, cm, sm, ce, se, w_exc, p)
    a = A21 * h
    m2, n2, e2, f2 = _rot(cm, sm, ce, se, rot, 1)
    k2 = rhs(q1 + a * k1[0], q2 + a * k1[1], qo + a * k1[2], w1 + a * k1[3], w2 + a * k1[4],
             wo + a * k1[5], m2, n2, e2, f2, w_exc, p)
    a1_, a2_ = A31 * h, A32 * h
    m3, n3, e3, f3 = _rot(cm, sm, ce, se, rot, 2)
    k3 = rhs(q1 + a1_ * k1[0] + a2_ * k2[0], q2 + a1_ * k1[1] + a2_ * k2[1],
             qo + a1_ * k1[2] + a2_ * k2[2], w1 + a1_ * k1[3] + a2_ * k2[3],
             w2 + a1_ * k1[4] + a2_ * k2[4], wo + a1_ * k1[5] + a2_ * k2[5],
             m3, n3, e3, f3, w_exc, p)
    b1_, b2_, b3_ = A41 * h, A42 * h, A43 * h
    m4, n4, e4, f4 = _rot(cm, sm, ce, se, rot, 3)
    k4 = rhs(q1 + b1_ * k1[0] + b2_ * k2[0] + b3_ * k3[0],
             q2 + b1_ * k1[1] + b2_ * k2[1] + b3_ * k3[1],
             qo + b1_ * k1[2] + b2_ * k2[2] + b3_ * k3[2],
             w1 + b1_ * k1[3] + b2_ * k2[3] + b3_ * k3[3],
             w2 + b1_ * k1[4] + b2_ * k2[4] + b3_ * k3[4],
             wo + b1_ * k1[5] + b2_ * k2[5] + b3_ * k3[5], m4, n4, e4, f4, w_exc, p)
    d1, d2, d3, d4 = A51 * h, A52 * h, A53 * h, A54 * h
    m5, n5, e5, f5 = _rot(cm, sm, ce, se, rot, 4)
    k5 = rhs(q1 + d1 * k1[0] + d2 * k2[0] + d3 * k3[0] + d4 * k4[0],
             q2 + d1 * k1[1] + d2 * k2[1] + d3 * k3[1] + d4 * k4[1],
             qo + d1 * k1[2] + d2 * k2[2] + d3 * k3[2] + d4 * k4[2],
             w1 + d1 * k1[3] + d2 * k2[3] + d3 * k3[3] + d4 * k4[3],
             w2 + d1 * k1[4] + d2 * k2[4] + d3 * k3[4] + d4 * k4[4],
             wo + d1 * k1[5] + d2 * k2[5] + d3 * k3[5] + d4 * k4[5], m5, n5, e5, f5, w_exc, p)
    g1, g2, g3, g4, g5 = A61 * h, A62 * h, A63 * h, A64 * h, A65 * h
    m6, n6, e6, f6 = _rot(cm, sm, ce, se, rot, 5)
    k6 = rhs(q1 + g1 * k1[0] + g2 * k2[0] + g3 * k3[0] + g4 * k4[0] + g5 * k5[0],
             q2 + g1 * k1[1] + g2 * k2[1] + g3 * k3[1] + g4 * k4[1] + g5 * k5[1],
             qo + g1 * k1[2] + g2 * k2[2] + g3 * k3[2] + g4 * k4[2] + g5 * k5[2],
             w1 + g1 * k1[3] + g2 * k2[3] + g3 * k3[3] + g4 * k4[3] + g5 * k5[3],
             w2 + g1 * k1[4] + g2 * k2[4] + g3 * k3[4] + g4 * k4[4] + g5 * k5[4],
             wo + g1 * k1[5] + g2 * k2[5] + g3 * k3[5] + g4 * k4[5] + g5 * k5[5],
             m6, n6, e6, f6, w_exc, p)
    f1, f3, f4, f5, f6 = B1 * h, B3 * h, B4 * h, B5 * h, B6 * h
    return (q1 + f1 * k1[0] + f3 * k3[0] + f4 * k4[0] + f5 * k5[0] + f6 * k6[0],
            q2 + f1 * k1[1] + f3 * k3[1] + f4 * k4[1] + f5 * k5[1] + f6 * k6[1],
            qo + f1 * k1[2] + f3 * k3[2] + f4 * k4[2] + f5 * k5[2] + f6 * k6[2],
            w1 + f1 * k1[3] + f3 * k3[3] + f4 * k4[3] + f5 * k5[3] + f6 * k6[3],
            w2 + f1 * k1[4] + f3 * k3[4] + f4 * k4[4] + f5 * k5[4] + f6 * k6[4],
            wo + f1 * k1[5] + f3 * k3[5] + f4 * k4[5] + f5 * k5[5] + f6 * k6[5])


@njit(cache=True)
def step_rk4(y, cm, sm, ce, se, w_exc, rot, dt, p):
    q1, q2, qo, w1, w2, wo = y[0], y[1], y[2], y[3], y[4], y[5]
    h2 = 0.5 * dt
    k1 = rhs(q1, q2, qo, w1, w2, wo, cm, sm, ce, se, w_exc, p)
    m2, n2, e2, f2 = _rot(cm, sm, ce, se, rot, 1)
    k2 = rhs(q1 + h2 * k1[0], q2 + h2 * k1[1], qo + h2 * k1[2], w1 + h2 * k1[3],
             w2 + h2 * k1[4], wo + h2 * k1[5], m2, n2, e2, f2, w_exc, p)
    k3 = rhs(q1 + h2 * k2[0], q2 + h2 * k2[1], qo + h2 * k2[2], w1 + h2 * k2[3],
             w2 + h2 * k2[4], wo + h2 * k2[5], m2, n2, e2, f2, w_exc, p)
    m4, n4, e4, f4 = _rot(cm, sm, ce, se, rot, 3)
    k4 = rhs(q1 + dt * k3[0], q2 + dt * k3[1], qo + dt * k3[2], w1 + dt * k3[3],
             w2 + dt * k3[4], wo + dt * k3[5], m4, n4, e4, f4, w_exc, p)
    g = dt / 6.0
    return (q1 + g * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            q2 + g * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
            qo + g * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]),
            w1 + g * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3]),
            w2 + g * (k1[4] + 2 * k2[4] + 2 * k3[4] + k4[4]),
            wo + g * (k1[5] + 2 * k2[5] + 2 * k3[5] + k4[5]))


@njit(cache=True)
def init_accumulator(y, clock, p, acc):
    """Start a statistics window at the current state."""
    acc[:] = 0.0
    dte = p[P_R1] * y[0] - p[P_R2] * y[1]
    acc[A_MIN] = np.inf
    acc[A_MAX] = -np.inf
    acc[A_LAST_DTE] = dte
    acc[A_REF] = dte
    se = math.sin(excitation_angle(clock[C_PHASE], p))
    acc[A_LAST_IN] = 1.0
    if p[P_CLUTCH_IN] > 0.5 and not p[P_THETA_I] * se - y[0] > 0.0:
        acc[A_LAST_IN] = 0.0
    acc[A_LAST_OUT] = 1.0
    if p[P_CLUTCH_OUT] > 0.5 and not y[1] - y[2] > 0.0:
        acc[A_LAST_OUT] = 0.0


@njit(cache=True)
def advance(y, clock, p, n, dte_out, acc):
    """
    Advance ``n`` fixed steps in place. Returns ``(status, steps_done)``.

    ``dte_out`` receives the DTE after every step when its length is at least ``n`` (pass an empty
    array to skip). ``acc`` accumulates statistics over the steps. On a fault (non-finite or
    beyond the fault limits) the step is not committed: ``y`` and ``clock`` keep the last good
    state and the status names the fault.
    """
    dt = p[P_DT]
    r1 = p[P_R1]
    r2 = p[P_R2]
    b = p[P_HALF_B]
    teeth = p[P_TEETH]
    ramp = p[P_RAMP]
    dte_lim = p[P_DTE_LIMIT]
    vel_lim = p[P_VEL_LIMIT]
    rk4 = p[P_METHOD] > 0.5
    last_stage = 3 if rk4 else 5
    clutch_in = p[P_CLUTCH_IN] > 0.5
    clutch_out = p[P_CLUTCH_OUT] > 0.5
    theta_i = p[P_THETA_I]
    exc_k = TWO_PI * p[P_ORDER] / teeth
    write = dte_out.shape[0] >= n
    phase = clock[C_PHASE]
    fm = clock[C_FM]
    target = clock[C_FM_TARGET]
    last = acc[A_LAST_DTE]
    ref = acc[A_REF]
    rot = np.empty(24)
    stage_rotations(fm, dt, p, rot)
    status = STATUS_OK
    done = n
    for i in range(n):
        th = TWO_PI * phase
        cm = math.cos(th)
        sm = math.sin(th)
        ce = math.cos(exc_k * phase)
        se = math.sin(exc_k * phase)
        w_exc = exc_k * fm
        if rk4:
            q1, q2, qo, w1, w2, wo = step_rk4(y, cm, sm, ce, se, w_exc, rot, dt, p)
        else:
            q1, q2, qo, w1, w2, wo = step_dp5(y, cm, sm, ce, se, w_exc, rot, dt, p)
        dte = r1 * q1 - r2 * q2
        if not abs(dte) < dte_lim:
            status = STATUS_DTE_FAULT
            done = i
            break
        if not (abs(w1) < vel_lim and abs(w2) < vel_lim and abs(wo) < vel_lim
                and abs(q1) < 1e300 and abs(qo) < 1e300):
            status = STATUS_VELOCITY_FAULT
            done = i
            break
        y[0] = q1
        y[1] = q2
        y[2] = qo
        y[3] = w1
        y[4] = w2
        y[5] = wo
        # excitation at the end of the step, for the clutch state there
        se_end = se * rot[4 * last_stage + 2] + ce * rot[4 * last_stage + 3]
        phase += fm * dt
        if phase >= teeth:
            phase -= teeth
        if fm != target:
            if ramp <= 0.0:
                fm = target
            elif fm < target:
                fm = min(target, fm + ramp * dt)
            else:
                fm = max(target, fm - ramp * dt)
            stage_rotations(fm, dt, p, rot)
        clock[C_STEP] += 1.0
        if write:
            dte_out[i] = dte
        # statistics
        d = dte - last
        last = dte
        acc[A_N] += 1.0
        acc[A_SUM_DDTE2] += d * d
        x = dte - ref
        acc[A_SUM_DTE] += x
        acc[A_SUM_DTE2] += x * x
        if dte < acc[A_MIN]:
            acc[A_MIN] = dte
        if dte > acc[A_MAX]:
            acc[A_MAX] = dte
        if dte < -b:
            acc[A_BACKSIDE] += 1.0
        elif dte <= b:
            acc[A_SEPARATED] += 1.0
        acc[A_SUM_THETA1] += q1
        acc[A_SUM_THETA2] += q2
        if clutch_in:
            if theta_i * se_end - q1 > 0.0:
                acc[A_LAST_IN] = 1.0
            else:
                acc[A_IN_DISENGAGED] += 1.0
                if acc[A_LAST_IN] > 0.5:
                    acc[A_IN_EVENTS] += 1.0
                acc[A_LAST_IN] = 0.0
        if clutch_out:
            if q2 - qo > 0.0:
                acc[A_LAST_OUT] = 1.0
            else:
                acc[A_OUT_DISENGAGED] += 1.0
                if acc[A_LAST_OUT] > 0.5:
                    acc[A_OUT_EVENTS] += 1.0
                acc[A_LAST_OUT] = 0.0
    clock[C_PHASE] = phase
    clock[C_FM] = fm
    acc[A_LAST_DTE] = last
    return status, done


@njit(cache=True)
def observe(y, clock, p, out):
    """Fill ``out`` (float64[O_SIZE]) with everything the nodes publish at this state."""
    q1, q2, qo, w1, w2, wo = y[0], y[1], y[2], y[3], y[4], y[5]
    phase = clock[C_PHASE]
    fm = clock[C_FM]
    r2 = p[P_R2]
    k = mesh_stiffness(phase, p)
    dte, ddte, beta, contact, force = mesh_force(q1, q2, w1, w2, k, p)
    w_exc = p[P_ORDER] * TWO_PI * fm / p[P_TEETH]
    phi = excitation_angle(phase, p)
    ripple = w_exc * w_exc * math.sin(phi)
    clamp = p[P_CLAMP] > 0.5
    if p[P_CLUTCH_IN] > 0.5:
        qi = p[P_THETA_I] * math.sin(phi)
        wi = p[P_THETA_I] * w_exc * math.cos(phi)
        tc1 = clutch_torque(qi - q1, wi - w1, p[P_KC], p[P_CC1], clamp)
        out[O_CLUTCH_IN_WINDUP] = qi - q1
        out[O_CLUTCH_IN_ENGAGED] = 1.0 if qi - q1 > 0.0 else 0.0
        driver_torque = tc1
    else:
        qi = q1
        wi = w1
        tc1 = 0.0
        out[O_CLUTCH_IN_WINDUP] = 0.0
        out[O_CLUTCH_IN_ENGAGED] = 1.0
        driver_torque = p[P_TI] - p[P_J1] * p[P_THETA_I] * ripple
    if p[P_CLUTCH_OUT] > 0.5:
        tc2 = clutch_torque(q2 - qo, w2 - wo, p[P_KC], p[P_CC2], clamp)
        out[O_CLUTCH_OUT_WINDUP] = q2 - qo
        out[O_CLUTCH_OUT_ENGAGED] = 1.0 if q2 - qo > 0.0 else 0.0
        load_torque = tc2
    else:
        tc2 = 0.0
        out[O_CLUTCH_OUT_WINDUP] = 0.0
        out[O_CLUTCH_OUT_ENGAGED] = 1.0
        load_torque = r2 * force
    out[O_THETA_I] = qi
    out[O_THETA1] = q1
    out[O_THETA2] = q2
    out[O_THETA_O] = qo
    out[O_OMEGA_I] = wi
    out[O_OMEGA1] = w1
    out[O_OMEGA2] = w2
    out[O_OMEGA_O] = wo
    out[O_DTE] = dte
    out[O_DTE_RATE] = ddte
    out[O_MESH_DEFLECTION] = beta
    out[O_MESH_FORCE] = force
    out[O_MESH_STIFFNESS] = k
    out[O_CLUTCH_IN_TORQUE] = tc1
    out[O_CLUTCH_OUT_TORQUE] = tc2
    out[O_DRIVER_TORQUE] = driver_torque
    out[O_LOAD_TORQUE] = load_torque
    out[O_CONTACT] = contact
