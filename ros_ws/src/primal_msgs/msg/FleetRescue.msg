# The rescue planner takes robots over from their planners, or hands them back (topic fleet/rescue).
# The sim applies it to the next step it resolves: from the fleet state after that step on, the
# robots named here show planner "rescue" and STATUS_RESCUE, their planners stay silent, and the sim
# accepts only rescue moves for them (and rescue moves only for them).
std_msgs/Header header
# The fleet state the decision was made on.
uint64 step
# Every robot the rescue commands from then on; empty: it hands them all back.
string[] robot_ids
# Why: "stall", "step_cap" (a new plan), "replan" (the last plan drifted from the fleet) or "done".
string reason
# Length of the plan (joint steps) and LaCAM's time for it; 0 when handing back.
uint32 planned_steps
float64 runtime_s
