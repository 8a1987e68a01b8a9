"""Topic names (relative, so a namespace moves the whole graph) and the joint name of the interface."""

INTERFACE_COMMAND = "interface_command"  # msd_node -> transfer_node: trajectory_msgs/JointTrajectory
ACTUATOR_COMMAND = "actuator_command"  # transfer_node -> beam_node: trajectory_msgs/JointTrajectory
INTERFACE_FORCE = "interface_force"  # beam_node -> msd_node: trajectory_msgs/JointTrajectory (effort)
LOAD_CELL = "load_cell"  # beam_node: geometry_msgs/WrenchStamped, force.z in N, one per sample
ENCODER = "encoder"  # beam_node: sensor_msgs/JointState, tip displacement (m) and velocity (m/s)
BEAM_PROFILE = "beam_profile"  # beam_node (FE beam): sensor_msgs/JointState, one joint "x=<pos>m" per FE node
ESTIMATED_LOOP_DELAY = "estimated_loop_delay"  # analysis_node: std_msgs/Float64, the transfer delay (s) from J1
RUN_STATUS = "run_status"  # every node: diagnostic_msgs/DiagnosticStatus when it finishes (latched)
SAFETY_STATUS = "safety_status"  # transfer_node: diagnostic_msgs/DiagnosticStatus, armed or stopped and why (latched)
SAFETY_RESET = "safety_reset"  # transfer_node: std_srvs/Trigger, clears the latched stop (refused while it holds)
CLOCK_SYNC = "clock_sync"  # every loop node in real time: sensor_msgs/TimeReference, clock offset exchanges
DIAGNOSTICS = "/diagnostics"  # diagnostic_msgs/DiagnosticArray
JOINT_NAME = "interface"
