# Diagnostic snapshot of the controller for one plant step. All quantities are nondimensional.

# stamp = simulation/ROS time at which the status was produced.
std_msgs/Header header

# Plant step index k of the TrussState sample this status refers to.
uint64 step

# Control law in use: a registered law's name ("off", "fl", "fuzzy", "adaptive", "smc", "pid",
# "fuzzy_smc", or a plugin's; docs/control_laws.md).
string mode

# Tracking error x~ = x - x_d.
float64 error

# Tracking error rate d(x~)/dtau.
float64 error_dot

# The law's combined error (sliding variable): s = k1 * error_dot + k0 * error for the FL laws,
# s = error_dot + lambda * error for smc and fuzzy_smc, s = kd * error_dot + kp * error for pid.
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

# The law's own terms, one value per name in term_names (smc, fuzzy_smc: "switching"; pid:
# "integral"; each law's are listed in docs/control_laws.md); empty for the paper's laws.
string[] term_names
float64[] terms
