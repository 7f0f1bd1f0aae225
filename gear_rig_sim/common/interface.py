"""
Names and layouts of the rig's ROS interface, shared by the nodes and their clients.

Only standard message types are used. Everything a client needs to decode is here, and
the README's Topics section explains it; nothing in this module imports rclpy.

Topics published by ``sim_node`` (all stamps are sim time):

``joint_states`` (sensor_msgs/JointState)
    names ``driver, gear1, gear2, load``; position: vibration angle about the nominal rigid-body
    rotation [rad]; velocity [rad/s]; effort: drive torque into the body [N m] (driver: torque it
    delivers to gear 1; gear1: mesh torque it transmits r1*F; gear2: mesh torque it receives
    r2*F; load: torque it receives, Tc2 with an output clutch, else r2*F).
``mesh_state`` (sensor_msgs/JointState)
    names ``dte, mesh_deflection``; position: DTE = r1*th1 - r2*th2 and the tooth deflection
    beta [m]; velocity: their rates [m/s]; effort: the mesh force F and its elastic part
    k(t)*beta [N].
``clutch_states`` (sensor_msgs/JointState)
    one name per clutch present, ``clutch_in`` (driver to gear 1) and/or ``clutch_out`` (gear 2
    to load); position: wind-up (relative) angle [rad], engaged iff > 0; velocity: relative speed
    [rad/s]; effort: transmitted torque [N m]. Empty names in NC.
``clutch_engaged`` (sensor_msgs/JointState)
    the same names; position 1.0 engaged, 0.0 disengaged (so it plots as a step trace).
``dte_batch`` (std_msgs/Float64MultiArray)
    every integration step's DTE of one tick, lossless. ``layout.data_offset`` = DTE_HEADER_SIZE
    header values come first (indices ``H_*`` below), then ``layout.dim[0].size`` DTE samples [m].
``dte_bundle`` (std_msgs/Float64MultiArray)
    the same ``dte_batch`` messages, several in one, for a reader that wants fewer, bigger
    messages (``live_view``): every message sent to a reader costs the sim time in ``publish``
    (docs/sim_node.md). Published only while something subscribes, at most every BUNDLE_PERIOD of
    wall time, and at once when the sim pauses or steps. ``layout.data_offset`` is 0 and
    ``layout.dim[i]`` (label ``dte_batch``) has the ``size`` of the i-th batch's data, header
    included, which follow one another in ``data``. Not recorded: the bag has ``dte_batch``.
``/clock`` (rosgraph_msgs/Clock), ``/diagnostics`` (diagnostic_msgs/DiagnosticArray).

Topics published by ``sweep_node`` (relative names, so under its namespace): ``sweep/odte``
(sensor_msgs/JointState, one per sweep point), ``sweep/point`` (std_msgs/Float64MultiArray) and
``sweep/summary`` (std_msgs/String, transient local); ``docs/sweep.md`` explains them.

Services of ``sim_node`` (std_srvs/Trigger): ``~/pause``, ``~/play``, ``~/step`` (advance
``step_ticks`` ticks while paused, returning when they are published), ``~/reset`` (static
equilibrium, parameters kept).
"""

JOINT_STATES = 'joint_states'
MESH_STATE = 'mesh_state'
CLUTCH_STATES = 'clutch_states'
CLUTCH_ENGAGED = 'clutch_engaged'
DTE_BATCH = 'dte_batch'
DTE_BUNDLE = 'dte_bundle'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
SWEEP_ODTE = 'sweep/odte'
SWEEP_POINT = 'sweep/point'
SWEEP_SUMMARY = 'sweep/summary'

JOINT_NAMES = ('driver', 'gear1', 'gear2', 'load')
MESH_NAMES = ('dte', 'mesh_deflection')

SRV_PAUSE = '~/pause'
SRV_PLAY = '~/play'
SRV_STEP = '~/step'
SRV_RESET = '~/reset'

# --- dte_batch header, float64 values before the samples ---
H_SEQUENCE = 0            # tick sequence number, +1 per batch, never reset
H_FIRST_STEP = 1          # global index of the step that produced the first sample (1-based)
H_FIRST_TIME = 2          # sim time of the first sample [s]
H_DT = 3                  # integration step [s]
H_MESH_FREQUENCY = 4      # mesh frequency at the start of the tick [Hz]
H_REVISION = 5            # count of accepted parameter changes in force for this tick
H_DTE_BEFORE = 6          # DTE at the start of the tick (the previous sample) [m]
H_HALF_BACKLASH = 7       # b in force for this tick [m]
H_CLUTCH_IN_DISENGAGED = 8    # steps of this tick with the input clutch disengaged
H_CLUTCH_OUT_DISENGAGED = 9   # steps of this tick with the output clutch disengaged
H_CLUTCH_IN_EVENTS = 10       # engaged-to-disengaged transitions of the input clutch
H_CLUTCH_OUT_EVENTS = 11      # engaged-to-disengaged transitions of the output clutch
H_SUM_THETA1 = 12         # sum over the tick's steps of theta1 [rad]
H_SUM_THETA2 = 13         # sum over the tick's steps of theta2 [rad]
H_EPOCH = 14              # number of re-initialisations (reset, clutch_config change)
H_MESH_FREQUENCY_END = 15  # mesh frequency at the end of the tick [Hz] (differs while ramping)
H_END_STATE = 16          # 6 values: the kernel state at the end of the tick, [theta1, theta2,
#                           theta_o [rad], omega1, omega2, omega_o [rad/s]] (vibration angles)
H_END_CLOCK = 22          # 4 values: the kernel clock there, [mesh phase [cycles], mesh frequency,
#                           its target [Hz], global step count]
DTE_HEADER_SIZE = 26

# --- dte_bundle: when the batches gathered go out ---
BUNDLE_PERIOD = 0.02      # wall seconds from a bundle's first batch to its sending, at most
BUNDLE_MAX_BATCHES = 48   # batches in one bundle, at most
BUNDLE_MAX_VALUES = 200_000   # float64 values in one bundle (1.6 MB), at most; a bigger batch
#                               goes alone

# --- sim control replies (the std_srvs/Trigger message of ~/pause, ~/play, ~/step, ~/reset) ---
# The message is a JSON object, so that a client reads the outcome and its numbers as data:
# ``status`` is one of REPLY_STATUSES, ``text`` says it for a person, and ``tick`` / ``epoch``
# give the sim's tick and re-initialisation count after the call.
REPLY_OK = 'ok'
REPLY_REFUSED = 'refused'        # not possible now (step while playing, play while faulted, ...)
REPLY_FAULT = 'fault'            # a numerical fault stopped the rig; ~/reset recovers
REPLY_STATUSES = (REPLY_OK, REPLY_REFUSED, REPLY_FAULT)


def sim_reply(status: str, text: str, **fields) -> str:
    """Return the Trigger message of a sim control service."""
    import json
    if status not in REPLY_STATUSES:
        raise ValueError(f'status {status!r} is not one of {REPLY_STATUSES}')
    return json.dumps({'status': status, 'text': text, **fields})


def read_sim_reply(message: str) -> dict:
    """Return the fields of a sim control reply; ``status`` is ``None`` if it is not one."""
    import json
    try:
        reply = json.loads(message)
    except (TypeError, ValueError):
        return {'status': None, 'text': message}
    if not isinstance(reply, dict) or reply.get('status') not in REPLY_STATUSES:
        return {'status': None, 'text': message}
    return reply


# --- sweep/point layout: the numeric columns of the sweep CSV, in CSV order ---
POINT_FIELDS = ('direction', 'point', 'mesh_frequency_hz', 'shaft_speed_rpm', 'odte_m',
                'dte_rms_m', 'dte_mean_m', 'dte_min_m', 'dte_max_m',
                'backside_contact_fraction', 'separation_fraction',
                'clutch_in_disengaged_fraction', 'clutch_out_disengaged_fraction',
                'clutch_in_disengage_events', 'clutch_out_disengage_events',
                'gear1_displacement_rad', 'gear2_displacement_rad')
P_DIRECTION = 0                     # +1 up, -1 down
P_POINT = 1                         # index in the sweep (0-based, the CSV's `point`)
P_MESH_FREQUENCY = 2                # [Hz]
P_SHAFT_SPEED = 3                   # [rpm]
P_ODTE = 4                          # eq. (8) [m]
P_DTE_RMS = 5                       # [m]
P_DTE_MEAN = 6                      # [m]
P_DTE_MIN = 7                       # [m]
P_DTE_MAX = 8                       # [m]
P_BACKSIDE_FRACTION = 9
P_SEPARATION_FRACTION = 10
P_CLUTCH_IN_DISENGAGED_FRACTION = 11
P_CLUTCH_OUT_DISENGAGED_FRACTION = 12
P_CLUTCH_IN_EVENTS = 13
P_CLUTCH_OUT_EVENTS = 14
P_GEAR1_DISPLACEMENT = 15           # mean theta1 over the window [rad]
P_GEAR2_DISPLACEMENT = 16           # mean theta2 over the window [rad]


# then the response analysis of the point (NaN where the sweep runs without analysis)
P_AMP_MESH_ORDER_0P5 = 17           # single-sided DTE amplitude at 0.5 x fm [m]
P_AMP_MESH_ORDER_1 = 18             # ... at 1 x fm [m]
P_AMP_MESH_ORDER_2 = 19             # ... at 2 x fm [m]
P_AMP_MESH_ORDER_3 = 20             # ... at 3 x fm [m]
P_POINCARE_PERIOD = 21              # n of a period-n response, 0 where none
P_RESPONSE_CLASS = 22               # RESPONSE_CLASS_CODES
P_LYAPUNOV_EXPONENT = 23            # largest Lyapunov exponent [1/s], NaN where not computed
POINT_ANALYSIS_FIELDS = ('amp_mesh_order_0p5_m', 'amp_mesh_order_1_m', 'amp_mesh_order_2_m',
                         'amp_mesh_order_3_m', 'poincare_period', 'response_class',
                         'lyapunov_exponent_per_s')
POINT_SIZE = 24
#: response_class as a number on sweep/point: periodic (period-n, n in P_POINCARE_PERIOD)
RESPONSE_CLASS_CODES = {'undetermined': 0.0, 'periodic': 1.0, 'quasi-periodic': 2.0,
                        'chaotic': 3.0}


def response_class_code(name) -> float:
    if name is None:
        return float('nan')
    if str(name).startswith('period-'):
        return RESPONSE_CLASS_CODES['periodic']
    return RESPONSE_CLASS_CODES.get(str(name), float('nan'))


def point_values(row: dict) -> list[float]:
    """Return the ``sweep/point`` data of a result row (direction as +1 up / -1 down)."""
    out = [float(row[k]) if k != 'direction' else (1.0 if row[k] == 'up' else -1.0)
           for k in POINT_FIELDS]
    for k in POINT_ANALYSIS_FIELDS:
        if k == 'response_class':
            out.append(response_class_code(row.get(k)))
        else:
            out.append(float(row.get(k, float('nan'))))
    return out
