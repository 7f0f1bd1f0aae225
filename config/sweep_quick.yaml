# sweep_node preset: a quick look across the NC resonance (48 points, about a second or two).
# Small windows (2e4 settle + 5e3 average steps) instead of the paper's 1e5 + 1e4, so the
# numbers are not the paper's; the up sweep jumps up between 2208 and 2252 Hz and the down
# sweep stays on the upper branch down to 2000 Hz.
#   ros2 run gear_rig_sim sweep_node --ros-args --params-file config/sweep_quick.yaml
sweep_node:
  ros__parameters:
    sim_node: /sim_node
    f_start: 2000.0
    f_stop: 3200.0
    ratio: 1.02
    direction: updown
    settle_steps: 20000
    average_steps: 5000
    clutch_config: NC
    excitation: none
    output_dir: .
    output_name: sweep_quick
