# Two simulated robots in one world (namespaces robot1 and robot2), a teacher for each and one recorder of
# both robots' topics. Start a demonstration with the teacher's ~/start, e.g.
#   ros2 service call /robot1/lmc_teacher/start std_srvs/srv/Trigger
# and a bag with /lmc_recorder/start and /lmc_recorder/stop. The bases stand 0.8 m apart on either side of the
# one task object, both within reach of its start poses: demonstrate with one robot at a time.
launch:
- arg: {name: world, default: valley, description: world to simulate}
- arg: {name: out, default: bags, description: folder for the bags}
- node:
    pkg: lmc
    exec: sim
    name: lmc_sim
    output: screen
    param:
    - {name: world, value: $(var world)}
    - {name: robots, value: [robot1, robot2]}
    - {name: robot_bases, value: [0.0, 0.4, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -0.4, 0.0, 0.0, 0.0, 0.0, 1.0]}
- node:
    pkg: lmc
    exec: teacher
    name: lmc_teacher
    namespace: robot1
    output: screen
    param:
    - {name: world, value: $(var world)}
- node:
    pkg: lmc
    exec: teacher
    name: lmc_teacher
    namespace: robot2
    output: screen
    param:
    - {name: world, value: $(var world)}
    - {name: seed, value: 1}
- node:
    pkg: lmc
    exec: recorder
    name: lmc_recorder
    output: screen
    param:
    - {name: output_dir, value: $(var out)}
    - {name: use_sim_time, value: true}
    - name: topics
      value: [/robot1/tcp_pose, /robot1/tcp_twist, /robot1/ft_wrench, /robot1/teacher_wrench,
              /robot2/tcp_pose, /robot2/tcp_twist, /robot2/ft_wrench, /robot2/teacher_wrench]
