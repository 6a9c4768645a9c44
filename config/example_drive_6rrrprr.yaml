# The paper's 6-RR-RP-RR manipulator (config/paper_6rrrprr.yaml, unchanged) with an example
# ball-screw drive in every leg (issue 12): section actuator.drive below.
# Units: lengths m, angles deg, masses kg, inertias kg·m², accelerations m/s², forces N.
# Every key is required (in actuator.drive all but torque_constant); unknown keys are refused.

geometry:
  base_joint_height: 0.027        # H_h: height of the base joint points above O_B (m)
  platform_joint_depth: 0.026     # H_p: depth of the platform joint points below O_P (m)
  home_height: 0.295              # H: home height of O_P above O_B (m)
  base_radius: 0.160              # r_b: radius of the base joint circle (m, > 0)
  platform_radius: 0.125          # r_p: radius of the platform joint circle (m, > 0)
  base_pair_angle: 96.0           # θ_b: angle between the two base joints of a pair (deg)
  platform_pair_angle: 24.0       # θ_p: angle between the two platform joints of a pair (deg)

joints:
  base_offset: 0.010              # U_b = D–H a_2: offset between the base RR-joint axes (m, ≥ 0)
  platform_offset: 0.010          # U_p = −D–H a_6: offset between the platform RR-joint axes (m, ≥ 0)
  stroke: [0.20, 0.28]            # actuator joint q4 limits [min, max] (m)

actuator:
  max_force: 1000.0               # plausibility bound on |f_4jz| (N): larger results are rejected
  # Optional, each one number or a list of six (legs 1…6): the legs' friction at the actuator
  # joint, f = F_v·q̇4 + F_c·tanh(q̇4/v_c), added to the actuator forces (not the drive's own).
  # leg_viscous_friction: 0.0     # F_v (N·s/m, ≥ 0; default 0)
  # leg_coulomb_friction: 0.0     # F_c (N, ≥ 0; default 0)
  # leg_coulomb_velocity: 0.001   # v_c (m/s, > 0; default 0.001): smooths the sign of q̇4
  # A 200 W AC servo motor on a 16 mm ball screw with a 5 mm lead, direct (coupling) drive.
  # Motor: Yaskawa SGMP-02B (100 VAC, 200 W, rated torque 0.637 N·m, peak 1.91 N·m, 3000 r/min),
  #   "Ratings and Specifications of 100-VAC SGMP Servomotors", Yaskawa Σ-series SGM/SGMP servomotor
  #   user's manual §5.2, p. 227 (https://manualshive.com/en/manual/yaskawa/sgm-a3/3742213?page=239):
  #   rotor moment of inertia 0.209e-4 kg·m² (incremental encoder, no brake), torque constant
  #   0.258 N·m/A (rms).
  # Screw: 16 mm steel shaft, 5 mm lead; its inertia π·ρ·l·d⁴/32 with ρ = 7850 kg/m³ and
  #   l = 0.30 m (stroke 0.20…0.28 m and journals) is 1.52e-5 kg·m²; ball-nut efficiency 0.9
  #   ("from 0.9 for ballnut to 0.3 for Acme", https://www.smallmotors.com/html/lead_screws.html;
  #   catalogues give 0.85–0.95).
  # Illustrative, not from a catalogue: the friction figures.  τ_c = 0.03 N·m (5 % of the
  #   rated torque: preloaded-nut drag, seals, support bearings) and b_m = 1e-4 N·m·s/rad
  #   (0.03 N·m at 3000 r/min) are of the size such drives show; ω_c = 0.5 rad/s (5 r/min)
  #   smooths the Coulomb term far below operating speeds.
  drive:
    screw_lead: 0.005             # m of q4 per screw revolution (> 0)
    gear_ratio: 1.0               # motor revolutions per screw revolution (> 0): coupling
    efficiency: 0.9               # η in (0, 1]: ball nut
    rotor_inertia: 3.61e-5        # J_m (kg·m², ≥ 0): rotor 2.09e-5 + screw 1.52e-5
    viscous_friction: 1.0e-4      # b_m (N·m·s/rad at the motor, ≥ 0), illustrative
    coulomb_friction: 0.03        # τ_c (N·m at the motor, ≥ 0), illustrative
    coulomb_velocity: 0.5         # ω_c (rad/s, > 0): τ_c·tanh(ω_m/ω_c)
    torque_constant: 0.258        # K_t (N·m/A, > 0; optional: motor currents), SGMP-02B

gravity: [0.0, 0.0, -9.8]         # g in the base frame B (m/s²)

# Link L_ij carries frame F_ij (D–H frame i of leg j); MP carries the platform frame P.
# com: centre of mass in the link's own frame (m); inertia about the centre of mass, axes
# parallel to that frame (kg·m²): the principal moments [Ixx, Iyy, Izz] (as here), or the full
# matrix [Ixx, Iyy, Izz, Ixy, Ixz, Iyz], Ixy… its off-diagonal elements (−∫xy dm, as URDF's ixy).
# It must be a rigid body's: positive semi-definite, each principal moment ≤ the other two's sum.
links:
  L1: {mass: 0.155, com: [0.005, 0.0, 0.0],    inertia: [2.5e-5, 2.6e-5, 2.6e-5]}   # base RR cross
  L2: {mass: 2.0,   com: [0.0, -0.067, 0.0],   inertia: [3.2e-3, 2.1e-3, 3.2e-3]}   # motor housing (mass assumed, spec §4 †)
  L3: {mass: 0.43,  com: [0.0, 0.0, 0.133],    inertia: [8.8e-4, 8.8e-4, 3.0e-5]}   # screw tube (Ixx sign corrected, spec §4 ‡)
  L4: {mass: 0.8,   com: [0.0, 0.0, -0.066],   inertia: [1.4e-3, 1.4e-3, 3.2e-5]}   # push rod (Izz corrected, spec §4 ‡)
  L5: {mass: 0.155, com: [-0.005, 0.0, 0.0],   inertia: [2.5e-5, 2.6e-5, 2.6e-5]}   # platform RR cross
  MP: {mass: 3.5,   com: [0.0, 0.0, -0.011],   inertia: [2.5e-2, 2.5e-2, 4.8e-2]}   # mobile platform
