"""lmc: the application on top of the four packages.

The ``lmc`` command (:mod:`lmc.cli`), node orchestration (:mod:`lmc.procs`, :mod:`lmc.ros_client`,
:mod:`lmc.execute`, :mod:`lmc.record`, :mod:`lmc.demo`), the benchmark harness (:mod:`lmc.bench`) and run
plots. It is the only package that may import every other one; it imports node modules only to start them.
"""
