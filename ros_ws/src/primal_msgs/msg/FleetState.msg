# The whole fleet at one step: one message, one buffer per field. Index i of every array below is the
# same robot (robot_ids[i]); the fields and constants are RobotState's, which carries one robot's state.
# Flat arrays keep a 1024-robot state one message of a few buffers instead of 1024 nested messages.
std_msgs/Header header
# Grows by one per fleet step.
uint64 step

string[] robot_ids
# RobotState.KIND_* constants.
uint8[] kind
# Cells and goals as GridCell has them: x the column, y the row, from the map origin (bottom-left).
int32[] cell_x
int32[] cell_y
int32[] goal_x
int32[] goal_y
# RobotState.STATUS_* constants.
uint8[] status
# GridMove's action constants.
uint8[] last_action
bool[] last_move_failed
uint32[] steps_on_goal
# Lifelong runs: goals each robot has reached so far (0 in one-shot runs).
uint32[] goals_reached
# Fleet step of each robot's last position report.
uint64[] last_update_step
# Who commands each robot: "primal", "pibt", "rescue" or "none".
string[] planner
