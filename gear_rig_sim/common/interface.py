"""Names and layouts of the rig's ROS interface, shared by the nodes and their clients.

Only standard message types are used. Everything a client needs to decode is here, and
``docs/interface.md`` explains it; nothing in this module imports rclpy.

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
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
SWEEP_ODTE = 'sweep/odte'
SWEEP_POINT = 'sweep/point'
SWEEP_SUMMARY = 'sweep/summary'

JOINT_NAMES = ('driver', 'gear1', 'gear2', 'load')
MESH_NAMES = ('dte', 'mesh_deflection')
CLUTCH_NAMES = ('clutch_in', 'clutch_out')

SRV_PAUSE = '~/pause'
SRV_PLAY = '~/play'
SRV_STEP = '~/step'
SRV_RESET = '~/reset'
#: The ~/reset answer: clients read the tick and epoch of the reset from it.
RESET_MESSAGE = 'reset to static equilibrium at tick {tick} (epoch {epoch})'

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
DTE_HEADER_SIZE = 16
