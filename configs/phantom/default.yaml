# Phantoms of the synthetic dataset (servo.world.phantom). Training cases cycle over the ten
# training hues; test cases use the held-out hue (servo.world.appearance.HELD_OUT_HUE).
paper_fraction: 0.5          # fraction of training cases on the paper's paths A-D (others random)
test_paths: [A, B, C, D]     # paths of the held-out-hue test cases (cycled)
max_curvature: 0.0067        # random paths: max curvature (1/mm), i.e. radius >= 150 mm
artefacts:                   # per-frame image artefacts (servo.world.appearance.Artefacts)
  noise_std: 0.012
  flicker: 0.08
  blur_prob: 0.1
  bubbles: 2
wall:                        # wall contact (servo.world.contact.ContactParams), also used by the sim rig
  stiffness_n_mm: 0.3        # silicone wall: normal force per mm of indentation (> 0)
  max_indent_mm: 1.5         # then the rigid mould: nothing indents further ([0, 7.5) and < robot radius)
  friction: 0.4              # Coulomb coefficient, robot on silicone (>= 0)
