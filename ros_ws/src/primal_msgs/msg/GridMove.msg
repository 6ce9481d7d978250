# One grid move commanded to one robot for one fleet step.
std_msgs/Header header
string robot_id
# The fleet step this move is for.
uint64 step

uint8 STAY=0
# NORTH is +y (one row up from the map origin).
uint8 NORTH=1
# EAST is +x (one column right).
uint8 EAST=2
uint8 SOUTH=3
uint8 WEST=4
uint8 action

# The policy's probability of each action, indexed by the constants above;
# uniform from a planner with no preference among the moves it did not ask
# for ("pibt"); all zero for a bare command (the sim's shield takes it first).
float32[5] probabilities
# Who chose it, e.g. "primal", "pibt" or "rescue".
string source
