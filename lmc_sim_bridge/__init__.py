"""The simulated robot: worlds as data, PyBullet physics (one BulletClient per world), scripted teacher,
and the CLI that wires sim, teacher, recorder, learner and executor together.
The physics and teacher modules never import rclpy (only ``lmc_sim_bridge.nodes`` and the CLI's ROS parts)."""
