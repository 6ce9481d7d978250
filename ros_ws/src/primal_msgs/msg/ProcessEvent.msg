# A process of the scene that exited, was restarted or was given up on, as
# fleet_bringup's supervision saw it; published on fleet/supervision.
std_msgs/Header header
# 1, 2, ... in the order the supervisor saw them, over the whole scene: a
# restarted sim logs each once.
uint32 seq
# The node name, e.g. planner_robot_1, agv_bridge_robot_0, sim_node.
string process
# "exited", "restarted" or "given_up".
string event
# The exit status ("exited"; -9: SIGKILL), else 0.
int32 status
# The last step in the sim's event log when it happened; -1 before the first.
int64 step
# "restarted": seconds it was down; else 0.
float64 downtime_s
