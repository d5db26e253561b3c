# Video-endoscope look of the renderer (servo/world/endoscope.py; ours, not the paper's), drawn
# once per case for ``share`` of the cases of lumenseg-synth. share 0 (the default) renders exactly
# as before (plain phantom shading), so existing datasets and the sim acceptance stay reproducible:
#   lumenseg-synth out=data/endo cases=24 frames=30 endoscope.share=0.7
# Every [lo, hi] is a uniform range (domain randomisation); probabilities are per case
# (border, octagon, blood, realism) or per frame (motion blur, defocus, JPEG).
share: 0.0                   # fraction of the cases with the look (the others: plain renders)
look:
  hue: [-15.0, 35.0]         # deg: mucosa pink / red / orange (wraps: -15 = 345)
  saturation: [0.3, 0.75]
  value: [0.55, 0.95]
  vessels: [30, 160]         # vessels drawn in the wall texture
  fold_depth: [0.04, 0.22]   # ring folds (fraction of the radius; shading normals)
  fold_period_mm: [7.0, 16.0]
  fov_deg: [100.0, 130.0]    # horizontal field of view
  mask_depth_mm: [15.0, 25.0] # the lumen label: rays longer than this before meeting the wall
  falloff: [2.0, 3.0]        # light fall-off exponent (2: inverse square; more: absorbed in fluid)
  dark_at_mask: [0.005, 0.03] # relative irradiance at the mask depth (where the dark lumen begins)
  vignette_pow: [0.5, 2.5]   # cos(theta)^p
  ambient: [0.0, 0.06]
  specular: [0.3, 1.6]       # wet highlights (Blinn-Phong, half vector = view direction)
  shininess: [20.0, 120.0]
  wetness: [0.05, 0.35]      # fraction of the wall wet enough to sparkle
  haze: [0.0, 0.12]          # scattered-light veil (x tissue colour), at the tone curve's input
  haze_mm: [10.0, 50.0]      # depth scale of the veil (mm)
  exposure: [0.6, 1.6]       # auto exposure: the frame's 75th luminance percentile -> this, then 1 - exp(-x)
  gamma: [1.8, 2.6]
  white_balance: [0.8, 1.2]  # per-channel gain, drawn per channel
  shot_noise: [0.0, 0.01]    # variance per unit of exposed linear radiance
  read_noise: [0.0, 0.02]    # std, exposed linear radiance
  flicker: [0.0, 0.08]       # per-frame brightness amplitude
  border_radius: [0.72, 0.95] # fraction of half the diagonal (deploy.fov.shapes.scope_border)
  border_level: [0, 14]      # grey of the border's dark noise (<= 20, below the FOV rule's black_max 32)
  jpeg_quality: [25, 90]
  motion_blur_px: [0.02, 0.06] # kernel length, fraction of the width
  defocus_px: [0.002, 0.012] # blur sigma, fraction of the width
  blood: [0.2, 0.6]          # opacity of a blood patch
  border_prob: 0.8           # cases with a scope border (octagon or circle)
  octagon_prob: 0.6
  motion_blur_prob: 0.25
  defocus_prob: 0.4
  jpeg_prob: 0.8
  blood_prob: 0.2
  realism_prob: 0.6          # scene effects of servo/world/realism.py (folds, bubbles, fluid, tool)
