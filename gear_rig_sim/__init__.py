"""gear_rig_sim: a virtual spur-gear test rig with optional one-way clutches, as ROS 2 nodes."""
