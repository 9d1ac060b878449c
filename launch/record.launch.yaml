# One simulated robot, the scripted teacher and the recorder; the demo driver records `count`
# demonstrations of `world` into out/<world>_<index>/ (rosbag2, MCAP), as `lmc record-demos` does, and the
# launch ends when it is done.
#   ros2 launch lmc record.launch.yaml out:=bags count:=2     (a Jazzy install)
#   lmc launch launch/record.launch.yaml out:=bags count:=2   (pip install)
launch:
- arg: {name: world, default: valley, description: world to demonstrate}
- arg: {name: out, default: bags, description: folder for the bags}
- arg: {name: count, default: "1", description: number of demonstrations}
- arg: {name: first_index, default: "0", description: demo_index of the first demonstration}
- arg: {name: seed, default: "0", description: teacher seed}
- arg: {name: timeout, default: "60.0", description: wall seconds allowed per demonstration}
- node:
    pkg: lmc
    exec: sim
    name: lmc_sim
    output: screen
    param:
    - {name: world, value: $(var world)}
    # lockstep on the teacher: every teacher_wrench advances 2 ms, so demonstrations do not depend on DDS
    # delays or machine load
    - {name: lockstep, value: true}
    - {name: lockstep_topic, value: teacher_wrench}
    - {name: steps_per_command, value: 2}
    # ft_wrench in the F/T sensor's frame, as a driver publishes it; its pose on ft_sensor_pose (recorded)
    - {name: ft_frame, value: sensor}
- node:
    pkg: lmc
    exec: teacher
    name: lmc_teacher
    output: screen
    param:
    - {name: world, value: $(var world)}
    - {name: seed, value: $(var seed)}
- node:
    pkg: lmc
    exec: recorder
    name: lmc_recorder
    output: screen
    param:
    - {name: output_dir, value: $(var out)}
    # sim time for the messages without a header (teacher/phase)
    - {name: use_sim_time, value: true}
    - name: topics
      value: [tcp_pose, tcp_twist, ft_wrench, ft_sensor_pose, joint_states, teacher/intent, teacher/phase,
              teacher_wrench]
- node:
    pkg: lmc
    exec: demo_driver
    name: lmc_demo_driver
    output: screen
    on_exit: shutdown
    param:
    - {name: world, value: $(var world)}
    - {name: count, value: $(var count)}
    - {name: first_index, value: $(var first_index)}
    - {name: seed, value: $(var seed)}
    - {name: timeout, value: $(var timeout)}
