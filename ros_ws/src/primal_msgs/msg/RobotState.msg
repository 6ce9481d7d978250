# What the fleet knows about one robot at one step.

string robot_id

uint8 KIND_SIMULATED=0
uint8 KIND_PHYSICAL=1
uint8 kind

GridCell cell
GridCell goal

uint8 STATUS_IDLE=0
uint8 STATUS_MOVING=1
uint8 STATUS_ON_GOAL=2
uint8 STATUS_STALLED=3
uint8 STATUS_LOST=4
uint8 STATUS_STALE=5
uint8 STATUS_RESCUE=6
uint8 status

# One of GridMove's action constants.
uint8 last_action
bool last_move_failed
uint32 steps_on_goal
# Lifelong runs: goals this robot has reached so far (0 in one-shot runs).
uint32 goals_reached
# Fleet step of the robot's last position report.
uint64 last_update_step
# Who commands it: "primal", "rescue" or "none".
string planner
