# The paper's controller structure (Lazo et al. 2022): isotropic well, pinv(J_hat) fixed after
# calibration, insert only while rho < delta_c and never while bending. The well's default form
# is ours (huber); potential=paper is the paper's equations.
potential: huber         # huber (ours, default): v = -gain grad U, continuous | paper: the paper's
                         #   U (psi1 = min(1, rho/delta)), grad U = m dv/dt integrated (m = 1)
paper_damping_per_s: 2.0 # potential=paper: viscous damping b of the integrated velocity (ours; 0 = literal)
gain: 1.0                # 1/s: v = -gain r inside the well (bounded at gain * delta outside); paper: 1/s^2
gain_xy: null            # [gx, gy]: anisotropic well (beyond the paper)
delta_px: 25.0           # well border at 640 px width (scaled with the image width)
delta_c_ratio: 0.6       # insertion gate delta_c = 0.6 delta
qdot_step: 2.0           # insertion speed (mm/s)
qdot_max: [0.5, 0.5, 5.0]  # rev/s, rev/s (30 RPM motors), mm/s; the whole vector is scaled
smoothing_tau_s: 0.0     # first-order smoothing of v (grad U = m dv/dt); 0 = off
continuity_tau_s: 0.0    # continuity term when servoing (re)starts; 0 = off
pinv_sigma_min: 5.0      # px/rev: damping starts below this singular value
pinv_damping: 5.0        # px/rev
blend: false             # bend while inserting (not the paper's rule)
min_area: 0.0005         # detections smaller than this image fraction are not confident
max_area: 0.5            # a mask over more of the image is a wall close up, not a lumen: a miss
jacobian_update:         # online J_hat update (beyond the paper)
  enabled: false
  method: broyden        # broyden | rls
  alpha: 0.3
  min_dq_rev: 0.01
