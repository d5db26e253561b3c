# Mould of path A (straight): the 3-D printed box that holds the phantom, in the path model's
# frame (mm): origin at the centre of the phantom opening, z along the stage (insertion) axis,
# x to the right and y down as seen from the robot. Edit these numbers for your own mould.
path: A                 # centreline model (servo.world.phantom.paper_phantom) for the ICP and e_z
goal_mm: 130.0          # goal plane z (mm) in this frame (the paper's virtual goal line)
corners_mm:             # the eight corners, in the order the operator is asked to touch them
  - [-15.0, -15.0, 0.0]     # opening face, left top
  - [15.0, -15.0, 0.0]      # opening face, right top
  - [15.0, 15.0, 0.0]       # opening face, right bottom
  - [-15.0, 15.0, 0.0]      # opening face, left bottom
  - [-15.0, -15.0, 130.0]   # goal face, left top
  - [15.0, -15.0, 130.0]    # goal face, right top
  - [15.0, 15.0, 130.0]     # goal face, right bottom
  - [-15.0, 15.0, 130.0]    # goal face, left bottom
corner_names: ["opening face, left top", "opening face, right top", "opening face, right bottom", "opening face, left bottom", "goal face, left top", "goal face, right top", "goal face, right bottom", "goal face, left bottom"]
