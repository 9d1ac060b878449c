"""Learning from demonstrations: LMC (directions, compliant axes, stiffness), HMM segmentation, search.
Never imports rclpy (only ``lmc_learning.nodes`` does)."""
