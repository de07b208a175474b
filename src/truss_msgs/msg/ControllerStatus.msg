# Diagnostic snapshot of the controller for one plant step. All quantities are nondimensional.

# stamp = simulation/ROS time at which the status was produced.
std_msgs/Header header

# Plant step index k of the TrussState sample this status refers to.
uint64 step

# Controller mode: one of "off", "fl", "fuzzy", "adaptive".
string mode

# Tracking error x~ = x - x_d.
float64 error

# Tracking error rate d(x~)/dtau.
float64 error_dot

# Sliding variable s = k1 * error_dot + k0 * error.
float64 s

# Disturbance estimate d^ used by the controller.
float64 disturbance_estimate

# Normalised fuzzy rule activations psi_r (one per rule; empty if unused).
float64[] activations

# Fuzzy rule consequents D^_r (one per rule; same length as activations).
float64[] rule_outputs

# Control force before saturation.
float64 force_unsaturated

# Control force actually commanded (after saturation).
float64 force

# True if force_unsaturated was clipped to produce force.
bool saturated

# Why force is the safe command (zero) instead of the control law's output; '' when the law
# produced it. One of 'state_non_finite', 'state_out_of_bounds' (the state was rejected),
# 'state_stale' (no valid state within state_timeout), 'force_non_finite'.
string fault
