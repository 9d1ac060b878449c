"""The simulated robot: worlds as data (:mod:`~lmc_sim_bridge.worlds`, one module per family of worlds),
PyBullet physics (:mod:`~lmc_sim_bridge.physics`, one BulletClient per world), the simulator's core
(:mod:`~lmc_sim_bridge.sim_core`), the scripted teachers (:mod:`~lmc_sim_bridge.teacher` with the
:func:`~lmc_sim_bridge.teacher.make_teacher` factory, :mod:`~lmc_sim_bridge.search_teacher`, and what they
share in :mod:`~lmc_sim_bridge.teaching`) and the ROS nodes (:mod:`~lmc_sim_bridge.nodes`).
Only ``lmc_sim_bridge.nodes`` imports rclpy; of the project, the package imports only lmc_msgs_py."""
