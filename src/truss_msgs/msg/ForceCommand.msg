# Control force command sent from the controller to the plant. Nondimensional.

# stamp = simulation/ROS time at which the command was issued.
std_msgs/Header header

# Plant step index k of the TrussState sample this command answers.
uint64 step

# Nondimensional control force u to apply over the next plant step.
float64 force
