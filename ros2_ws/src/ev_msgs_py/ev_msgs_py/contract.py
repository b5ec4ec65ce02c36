"""The graph's message contract: topic names (relative, so a namespace isolates a graph), types,
QoS, and the layout of the labelled vectors. Standard common_interfaces types only.

Labelled vectors: a ``sensor_msgs/JointState`` whose ``name`` holds field labels with units and
``position`` the float64 values (``velocity``/``effort`` empty). JointState is the stamped
float64-array type of common_interfaces, so such a topic echoes as label/value pairs with a sim-
time stamp, is recorded losslessly and needs no custom .msg.
"""
from __future__ import annotations

from ev_core.closed_loop import MOTOR_STATE_KEYS
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

WHEELS = ('fl', 'fr', 'rl', 'rr')
WHEEL_JOINTS = tuple(f'{w}_wheel_joint' for w in WHEELS)

# Step topics: reliable, and the writer keeps its last STEP_HISTORY samples for readers that match
# late (transient local). DDS discovery is pairwise: a reader the player already counts may not be
# matched with every writer yet, and a volatile sample sent before the match never reaches it;
# with this history it arrives on the match. In lockstep every reader is within a few steps of
# the writer (the handshake), so nothing is overwritten; a slow extra subscriber (ev echo) loses
# old samples instead of stalling the graph.
STEP_HISTORY = 1000
STEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STEP_HISTORY, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# /clock as ROS publishes it (subscribers may be best effort, e.g. rclpy's TimeSource).
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
# Summaries and the end-of-cycle event: late joiners (ev echo, a recorder) get the last one.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

CLOCK = 'clock'
REFERENCE = 'reference'                 # labelled vector (REFERENCE_FIELDS), stamp t_k
COMMAND = 'vcu/command'                 # sensor_msgs/JointState, stamp t_k: torque per motor/brake
VCU_STATUS = 'vcu/status'               # labelled vector (VCU_FIELDS)
JOINT_STATES = 'joint_states'           # sensor_msgs/JointState of the four wheel joints
ODOM = 'odom'                           # nav_msgs/Odometry of the car
BATTERY = 'battery'                     # sensor_msgs/BatteryState
SUMMARY = 'loss/summary'                # diagnostic_msgs/DiagnosticArray, 1 Hz sim time + final
CYCLE_EVENT = 'cycle/event'             # std_msgs/Header: frame_id 'cycle_end' with the end stamp
DIAGNOSTICS = 'diagnostics'             # diagnostic_msgs/DiagnosticArray, each node at 1 Hz sim time
MOTOR_TIMEOUTS = 'motors/timeouts'      # std_msgs/Header: frame_id wheel, stamp the step the plant went on without it
MOTOR_ANSWERING = 'motors/answering'    # std_msgs/Header: frame_id wheel, stamp a step a drive marked failed answered


def motor_state_topic(wheel: str) -> str:
    return f'motors/{wheel}/state'     # labelled vector (MOTOR_FIELDS), stamp t_k: step k's losses


def motor_joint_topic(wheel: str) -> str:
    return f'motors/{wheel}/joint_state'   # sensor_msgs/JointState, stamp t_k: step-mean torque


REFERENCE_FIELDS = ('speed_reference_mps', 'speed_target_next_mps', 'step_s', 'grade',
                    'distance_reference_m', 'step_index', 'loop_index')


MOTOR_FIELDS = MOTOR_STATE_KEYS
VCU_FIELDS = ('step_s', 'speed_reference_mps', 'speed_mps', 'tracking_error_mps', 'wheel_torque_nm',
              'motor_demand_nm', 'friction_brake_nm', 'unmet_nm', 'beta', 'integrator_nm',
              'feedforward_nm', 'loop_index') + tuple(f'{w}_available' for w in WHEELS)

# What a complete lockstep graph subscribes to (the player waits for it before step 0).
MIN_SUBSCRIBERS = {
    REFERENCE: 6,            # vcu, vehicle_sim, four motor sims
    COMMAND: 4,              # four motor sims
    JOINT_STATES: 6,         # four motor sims, vcu (wheel speeds), cycle_player (releases the next step)
    VCU_STATUS: 2,           # vehicle_sim (brake, drive availability), loss_accountant
    **{f'motors/{w}/state': 2 for w in WHEELS},        # vehicle_sim, loss_accountant
    **{f'motors/{w}/joint_state': 1 for w in WHEELS},  # vehicle_sim
    MOTOR_TIMEOUTS: 1,       # vcu (drive failure detection)
    MOTOR_ANSWERING: 1,      # vcu (re-admits a failed drive that answers again)
    CYCLE_EVENT: 1,          # loss_accountant (every node's diagnostics listen too)
}

COMMAND_NAMES = tuple(f'{w}_motor' for w in WHEELS) + tuple(f'{w}_brake' for w in WHEELS)

TOPIC_TYPES = {
    CLOCK: 'rosgraph_msgs/msg/Clock',
    REFERENCE: 'sensor_msgs/msg/JointState',
    COMMAND: 'sensor_msgs/msg/JointState',
    VCU_STATUS: 'sensor_msgs/msg/JointState',
    JOINT_STATES: 'sensor_msgs/msg/JointState',
    ODOM: 'nav_msgs/msg/Odometry',
    BATTERY: 'sensor_msgs/msg/BatteryState',
    SUMMARY: 'diagnostic_msgs/msg/DiagnosticArray',
    CYCLE_EVENT: 'std_msgs/msg/Header',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    MOTOR_TIMEOUTS: 'std_msgs/msg/Header',
    MOTOR_ANSWERING: 'std_msgs/msg/Header',
    **{motor_state_topic(w): 'sensor_msgs/msg/JointState' for w in WHEELS},
    **{motor_joint_topic(w): 'sensor_msgs/msg/JointState' for w in WHEELS},
}
