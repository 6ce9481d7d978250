# The whole fleet at one step: one message, the robots named inside it.
std_msgs/Header header
# Grows by one per fleet step.
uint64 step
RobotState[] robots
