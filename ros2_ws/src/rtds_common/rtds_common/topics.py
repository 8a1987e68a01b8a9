"""Topic names (relative, so a namespace moves the whole graph), the joint name of the interface and those of the
numerical model's DOFs."""

INTERFACE_COMMAND = "interface_command"  # msd_node -> transfer_node: trajectory_msgs/JointTrajectory
ACTUATOR_COMMAND = "actuator_command"  # transfer_node -> beam_node: trajectory_msgs/JointTrajectory
INTERFACE_FORCE = "interface_force"  # beam_node -> msd_node: trajectory_msgs/JointTrajectory (effort)
LOAD_CELL = "load_cell"  # beam_node: geometry_msgs/WrenchStamped, force.z in N, one per sample
ENCODER = "encoder"  # beam_node: sensor_msgs/JointState, tip displacement (m) and velocity (m/s)
BEAM_PROFILE = "beam_profile"  # beam_node (FE beam): sensor_msgs/JointState, one joint "x=<pos>m" per FE node
NUMERICAL_STATE = "numerical_state"  # msd_node (numerical.* model): sensor_msgs/JointState, one joint per DOF
ESTIMATED_LOOP_DELAY = "estimated_loop_delay"  # analysis_node: std_msgs/Float64, the transfer delay (s) from J1
RUN_STATUS = "run_status"  # every node: diagnostic_msgs/DiagnosticStatus when it finishes (latched)
SAFETY_STATUS = "safety_status"  # transfer_node: diagnostic_msgs/DiagnosticStatus, armed or stopped and why (latched)
SAFETY_RESET = "safety_reset"  # transfer_node: std_srvs/Trigger, clears the latched stop (refused while it holds)
CLOCK_SYNC = "clock_sync"  # every loop node in real time: sensor_msgs/TimeReference, clock offset exchanges
DIAGNOSTICS = "/diagnostics"  # diagnostic_msgs/DiagnosticArray
JOINT_NAME = "interface"


def dof_joint_names(count: int) -> list[str]:
    """The joints of numerical_state: ``dof_0`` .. ``dof_<n-1>``, in the order of the model's matrices (0-based, as
    ``numerical.interface_dof``)."""
    return [f"dof_{j}" for j in range(count)]
