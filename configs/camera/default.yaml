# Tip camera of the renderer (servo.world.render.Renderer): the rig's 640x480 at half size.
width: 320                   # px
height: 240                  # px
fov_deg: 100.0               # horizontal field of view
mask_depth_mm: 25.0          # lumen = rays that travel farther than this before meeting the wall
far_mm: 500.0                # depth stored where no wall is hit within march_mm of arc length
march_mm: 90.0               # how far ahead (arc length) rays are traced
vignetting: 0.45             # brightness loss at the image corners (fraction)
gamma: 2.2
artefacts: true              # flicker, blur, bubbles and noise (seeded per frame)
border: none                 # none | circle | octagon: a real scope's black border around the field of view
border_radius: 0.8           # border radius, fraction of half the image diagonal (0.8: the circle meets the sides)
