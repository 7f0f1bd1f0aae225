# sweep_node preset: the paper's CB case, excitation driver (Figs. 6, 7); every other model value
# is the sim's (Table 1 by default). The paper's full sweep: 1000..5000 Hz mesh frequency at
# ratio 1.01, up then down (324 points), 1e5 settle + 1e4 average steps a point.
#   ros2 run gear_rig_sim sweep_node --ros-args --params-file config/sweep_cb_driver.yaml
# Writes sweep_cb_driver.csv and sweep_cb_driver.json into output_dir. docs/sweep.md lists every
# parameter; add others (backlash, clutch_stiffness, ...) as sim_parameters: ['NAME=VALUE'].
sweep_node:
  ros__parameters:
    sim_node: /sim_node
    f_start: 1000.0
    f_stop: 5000.0
    ratio: 1.01
    direction: updown
    settle_steps: 100000
    average_steps: 10000
    clutch_config: CB
    excitation: driver
    excitation_amplitude: 3.0e-06   # [m] the paper's excitation amplitude (Table 1 default)
    output_dir: .
    output_name: sweep_cb_driver
