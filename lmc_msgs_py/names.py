"""Topic, service and frame names shared by every node (relative names: a robot namespace prefixes them).

All vectors on these topics are in the ``world`` frame; wrenches are at the TCP unless said otherwise.
"""

WORLD_FRAME = "world"

# simulator -> everyone (per robot namespace)
TCP_POSE = "tcp_pose"  # geometry_msgs/PoseStamped, world
TCP_TWIST = "tcp_twist"  # geometry_msgs/TwistStamped, world, at the TCP
FT_WRENCH = "ft_wrench"  # geometry_msgs/WrenchStamped: environment -> tool, world, at the TCP; with the sim's
#                          ft_frame:=sensor in <ns>ft_sensor, about its origin (lmc_msgs_py.frames)
FT_SENSOR_POSE = "ft_sensor_pose"  # geometry_msgs/PoseStamped, world: pose of the <ns>ft_sensor frame
JOINT_STATES = "joint_states"  # sensor_msgs/JointState
OBJECT_POSE = "/object_pose"  # geometry_msgs/PoseStamped, world: the moving task object (floating worlds)
SIM_STATUS = "sim_status"  # std_msgs/String (JSON): controller active / holding / dropped counts
CLOCK = "/clock"  # rosgraph_msgs/Clock

# controllers -> simulator
WRENCH_COMMAND = "wrench_command"  # geometry_msgs/WrenchStamped, world, at the TCP
TWIST_COMMAND = "twist_command"  # geometry_msgs/TwistStamped, world, at the TCP (velocity-controlled robots)
TEACHER_WRENCH = "teacher_wrench"  # geometry_msgs/WrenchStamped, world, at the handle (wrist side)

# teacher ground truth
TEACHER_INTENT = "teacher/intent"  # geometry_msgs/Vector3Stamped, world, unit vector
TEACHER_PHASE = "teacher/phase"  # std_msgs/Int32
TEACHER_DONE = "teacher/done"  # std_msgs/Bool, latched: the scenario's goal was reached
TEACHER_HANDLE = "teacher/handle"  # geometry_msgs/PoseStamped, world: where a person holds the handle (flange)

# learner / executor
LEARNER_POLICY = "learner/policy"  # std_msgs/String, transient local: path of the newest policy
EXECUTOR_STATUS = "executor/status"  # std_msgs/String (JSON): state, phase, time in phase, last fault

# services (node-private, "~/" expanded by the node)
SRV_RESET = "~/reset"
SRV_START = "~/start"
SRV_STOP = "~/stop"
SRV_STATUS = "~/status"
SRV_LEARN = "~/learn"

DEFAULT_RECORD_TOPICS = [TCP_POSE, TCP_TWIST, FT_WRENCH, JOINT_STATES, TEACHER_INTENT, TEACHER_PHASE,
                         TEACHER_WRENCH]
