# Robot and actuator parameters (servo.world.robot.RobotParams.from_dict). Units in the key names.
# Used by lumenseg-synth's sim world and by the servo part's simulated rig.
segment_length_mm: 70.0      # steerable constant-curvature segment
body_length_mm: 58.0         # rigid body between stage and segment
robot_radius_mm: 5.0         # outer diameter 10 mm (wall contact margin = 7.5 - 5 mm)
pulley_radius_mm: 2.0        # motor pulley: cable travel = 2 pi r q
tendon_offset_mm: 4.0        # tendon distance from the neutral axis: theta = travel / offset
max_bend_rad: 1.57           # joint limit on each bending angle (q limit = 0.5 rev)
max_speed_rev_s: 0.5         # 30 RPM motor limit
motor_tau_s: 0.04            # first-order motor time constant
kp: 25.0                     # motor PID gains (1/s, 1/s^2, -) on position error (rev)
ki: 2.0
kd: 0.0
dead_zone_rev_s: 0.01        # commands below this speed do not move the motor
backlash_rev: 0.004          # play of each cable pair (total, motor revolutions)
stage_stroke_mm: 200.0       # linear stage q3 in [stage_min_mm, stroke]
stage_max_speed_mm_s: 10.0
stage_kp: 20.0               # stage P loop gain (1/s) on the integrated reference (the paper's proportional loop)
stage_feedforward: 0.0       # fraction of the velocity command fed forward (ours; 0 = the paper's P loop alone, 0..1)
stage_bandwidth_hz: 12.0     # stage drive: second-order response of the carriage speed to the P loop's demand (ours, Hz)
stage_damping: 1.0           # its damping ratio (1 = critically damped)
stage_max_accel_mm_s2: 50.0  # carriage acceleration limit (ours; a small stepper stage; > 0)
sag_rad: 0.02                # gravity sag: extra bending of the tip towards +y (down)
velocity_noise: 0.005        # motor speed noise, fraction of max speed (seeded)
substep_s: 0.002             # internal integration step
bending_stiffness_nmm2: 3000.0   # segment EI (N mm^2): each piece a rotational spring EI / (L / pieces) under wall contact
stall_force_n: 2.0           # axial wall friction (N) above which the insertion stalls (tip sticks)
stage_min_mm: -30.0          # stage lower limit (mm): the tip up to 30 mm in front of the opening (q3 = 0: at it)
segment_pieces: 4            # constant-curvature pieces the segment conforms with under wall contact (ours; 1: one arc)
