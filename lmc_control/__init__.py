"""Controllers: Cartesian impedance, LMC execution, online phase switching, safety.
Never imports rclpy (only ``lmc_control.nodes`` does) and never the simulator."""
