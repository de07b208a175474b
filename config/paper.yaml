# The paper's case (Heroncio et al., section "Numerical simulations"): SMA two-bar truss at
# theta = 0.69 under gamma sin(Omega tau), stabilised at x_d = 0.68 with lambda = 0.6 and
# +-20 % uncertainty on alpha2, alpha3. All quantities are nondimensional.
# Use with: ros2 run <pkg> <exe> --ros-args --params-file config/paper.yaml
#       or: scripts/simulate --params config/paper.yaml --periods 40 --out DIR
/**:
  ros__parameters:
    omega: 0.5                  # forcing frequency Omega (sets both sample rates)
    control_rate_factor: 200.0  # 200 Omega/pi control samples per unit tau
    time_mode: lockstep         # or realtime
    seconds_per_tau: 1.0        # ROS time per unit tau

truss_plant:
  ros__parameters:
    theta: 0.69
    gamma: 0.020
    xi: 0.05
    b: 0.866                    # cos(phi0), phi0 = 30 deg
    alpha2: 1.240e+2
    alpha3: 1.450e+4
    initial_state: [0.3, 0.0]
    plant_rate_factor: 1000.0   # 1000 Omega/pi samples per unit tau

fuzzy_fl_controller:
  ros__parameters:
    mode: fuzzy
    lambda: 0.6
    alpha2_hat: 1.0e+2          # -19 % of alpha2
    alpha3_hat: 1.15e+4         # -21 % of alpha3
    theta: 0.69
    b: 0.866
    xi: 0.05
    x_desired: [0.68, 0.0]
    fuzzy_centers: [-0.1, -0.05, -0.002, 0.002, 0.05, 0.1]
    fuzzy_outputs: [-0.05, -0.04, -0.025, 0.025, 0.04, 0.05]
    adaptation_rate: 50.0
    output_bound: 0.05
    force_limit: 10.0
    # the peer laws' own parameters (beyond the paper; docs/control_laws.md), as LAW.PARAM
    smc:
      switching_gain: 0.05      # kappa of u = ... - kappa sat(s/phi), s = e' + lambda e
      boundary_layer: 0.01      # phi
    pid:
      kp: 0.36                  # u = -kp e - kd e' - ki I
      kd: 1.2
      ki: 0.0
      integral_limit: 1.0       # |I| <= integral_limit (anti-windup)
    fuzzy_smc:
      switching_gain: 0.05
      boundary_layer: 0.01
