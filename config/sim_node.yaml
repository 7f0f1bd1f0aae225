# sim_node parameters: the defaults, which reproduce Table 1 of the paper.
# Generated from gear_rig_sim/model/params.py by `python -m gear_rig_sim.cli.param_docs
# --write`; use it as a template for --ros-args --params-file.
sim_node:
  ros__parameters:
    # --- model ---
    gear1_teeth: 50  # Number of teeth of gear 1; sets the shaft frequency omega = 2*pi*mesh_frequency/gear1_teeth
    gear1_base_radius: 0.07047  # [m] Base circle radius r1 of gear 1
    gear2_base_radius: 0.07047  # [m] Base circle radius r2 of gear 2
    gear1_inertia: 0.007875  # [kg m^2] Mass moment of inertia I1 of gear 1
    gear2_inertia: 0.007875  # [kg m^2] Mass moment of inertia I2 of gear 2
    driver_inertia: 0.007875  # [kg m^2] Inertia Ii of the driver and input shaft
    load_inertia: 0.007875  # [kg m^2] Inertia Io of the load and output shaft
    backlash: 0.0004  # [m] Total backlash 2b along the line of action
    mesh_stiffness: 462100000.0  # [N/m] Average mesh stiffness k0
    mesh_stiffness_ratio: 2.0  # Ratio of double- to single-tooth-contact stiffness of the rectangular stiffness wave (1 = constant stiffness)
    contact_ratio: 1.75  # Contact ratio; double-tooth contact lasts (contact_ratio - 1) of each mesh period
    mesh_stiffness_harmonics: 5  # Number R of Fourier terms of k(t) kept (0 = constant stiffness k0)
    mesh_damping_ratio: 0.07  # Mesh damping ratio zeta; c = 2*zeta*sqrt(k0/(r1^2/I1 + r2^2/I2))
    mesh_damping_in_backlash: true  # Mesh damping acts while the teeth are apart (as eq. 1 is written); false turns it off inside the gap
    clutch_config: 'NC'  # One-way clutches: NC none, CI at the driver, CO at the load, CB both
    clutch_stiffness: 15000.0  # [N m/rad] Engaged clutch stiffness Kc
    clutch_damping_ratio: 0.07  # Clutch damping ratio zeta_c; Cc = 2*zeta_c*sqrt(Kc*Ii)
    clutch_torque_clamp: false  # Forbid negative engaged clutch torque from the damping term
    input_torque: 150.0  # [N m] Static input torque Ti; the load torque is To = (r2/r1)*Ti
    excitation: 'none'  # Where the periodic excitation enters: none, driver, load, both
    excitation_amplitude: 3.0e-06  # [m] Excitation amplitude as a tangential displacement; Theta = amplitude / base radius
    excitation_order: 1  # Order p of the excitation; it runs at p*omega
    mesh_frequency: 1000.0  # [Hz] Mesh frequency fm (the authoritative speed); input shaft speed is 60*fm/gear1_teeth rpm
    speed_ramp_rate: 0.0  # [Hz/s] Rate at which the mesh frequency moves to a new setting (0 = a step)
    dt: 1.0e-05  # [s] Integration step
    integrator: 'dp5'  # Fixed-step scheme: dp5 (Dormand-Prince 5th order) or rk4
    fault_dte_limit: 0.01  # [m] A |DTE| beyond this is a numerical fault
    fault_velocity_limit: 10000.0  # [rad/s] A vibration velocity beyond this is a numerical fault
    # --- node operation ---
    steps_per_tick: 1000  # Integration steps per tick; parameter changes, publishing and sim control act on tick boundaries
    real_time_factor: 1.0  # Pacing of ticks against the wall clock (1 = real time, 0 = as fast as possible)
    fast_mode_publish_decimation: 10  # With real_time_factor 0, joint, mesh and clutch states and /clock are published every N ticks (DTE batches always every tick)
    diagnostics_period: 1.0  # [s] Wall-clock period of /diagnostics (0 = none)
    paused: false  # Start (or hold) the simulation paused
    step_ticks: 1  # Ticks that one call of ~/step advances
