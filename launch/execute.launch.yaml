# One simulated robot and the executor of a learned policy (a lifecycle node: it waits unconfigured).
#   ros2 launch lmc execute.launch.yaml policy:=policy.yaml
#   then: ros2 lifecycle set /lmc_executor configure; ros2 lifecycle set /lmc_executor activate;
#         ros2 service call /lmc_executor/start std_srvs/srv/Trigger
#   (pip install: lmc launch launch/execute.launch.yaml policy:=policy.yaml, or `lmc demo` end to end)
launch:
- arg: {name: policy, description: lmc-policy/1 YAML file to execute}
- arg: {name: world, default: valley, description: world to simulate}
- arg: {name: max_force, default: "50.0", description: measured force norm that stops execution (N)}
- node:
    pkg: lmc
    exec: sim
    name: lmc_sim
    output: screen
    param:
    - {name: world, value: $(var world)}
- node:
    pkg: lmc
    exec: executor
    name: lmc_executor
    output: screen
    param:
    - {name: policy, value: $(var policy)}
    - {name: max_force, value: $(var max_force)}
