# One sample of the truss plant state. All quantities are nondimensional.

# stamp = simulation/ROS time at which this sample was taken.
std_msgs/Header header

# Plant step index k; the sample is taken at tau = k * h (h = nondimensional step size).
uint64 step

# Nondimensional time tau of this sample (tau = k * h).
float64 tau

# Nondimensional position x = X / L0.
float64 x

# Nondimensional velocity dx/dtau.
float64 x_dot

# Control force u the plant applied up to this sample (held over the step that ended here;
# 0 at step 0). At a lockstep control instant the state goes out before its command, so
# this is the previous command, not the one answering this step.
float64 force

# Lockstep handshake: true when the plant waits for the ForceCommand whose step equals this
# sample's step before it integrates further (a control instant in time_mode 'lockstep').
# Always false in time_mode 'realtime', where the controller samples on its own timer.
bool command_requested
