# Moves for many robots for one fleet step, from a planner that decides them together (topic fleet/moves).
# The sim takes entry i as it takes a GridMove from robot_ids[i] on <robot_id>/move; a planner for one
# robot publishes GridMove there instead.
std_msgs/Header header
# The fleet step these moves are for.
uint64 step

string[] robot_ids
# GridMove's action constants, one per robot.
uint8[] actions
# Five per robot, as GridMove.probabilities: robot i's at [5 i, 5 i + 5). Empty when the moves did not
# come from a policy.
float32[] probabilities
# Who chose them, e.g. "primal" or "rescue".
string source
