# Object catalogue of sparsectl.robots scenes. Sizes in metres, masses in kg.
# Shapes: box (size: x y z full extents), cylinder (radius, height), sphere (radius).
# Where a seed paper only shows a photo, the size is our estimate (see docs/robots.md).
water_bottle:   # seed 000, power grasp: about 65 mm x 200 mm, 0.5 kg (a full 0.5 l bottle)
  shape: cylinder
  radius: 0.0325
  height: 0.20
  mass: 0.5
  friction: 0.9
  rgba: [0.55, 0.75, 0.95, 1.0]
eraser:         # seed 000, precision grasp: about 40 x 20 x 10 mm, 20 g
  shape: box
  size: [0.040, 0.020, 0.010]
  mass: 0.02
  friction: 1.0
  rgba: [0.95, 0.95, 0.9, 1.0]
carton:         # object 1 of the gesture pick-and-place paper (estimated from its photos)
  shape: box
  size: [0.055, 0.055, 0.090]
  mass: 0.12
  friction: 0.8
  rgba: [0.9, 0.7, 0.2, 1.0]
drink_can:      # its object 2 (estimate)
  shape: cylinder
  radius: 0.033
  height: 0.115
  mass: 0.25
  friction: 0.8
  rgba: [0.2, 0.5, 0.9, 1.0]
wooden_block:   # its object 3 (estimate)
  shape: box
  size: [0.045, 0.045, 0.045]
  mass: 0.06
  friction: 0.8
  rgba: [0.6, 0.4, 0.2, 1.0]
soft_ball:      # its object 4 (estimate)
  shape: sphere
  radius: 0.035
  mass: 0.05
  friction: 0.9
  rgba: [0.3, 0.8, 0.3, 1.0]
red_target:     # a pure red object for colour segmentation (perception issue)
  shape: box
  size: [0.04, 0.04, 0.04]
  mass: 0.05
  friction: 0.8
  rgba: [1.0, 0.0, 0.0, 1.0]
obstacle:       # a static obstacle for motion planning
  shape: box
  size: [0.06, 0.06, 0.25]
  mass: 0.0
  friction: 0.6
  rgba: [0.4, 0.4, 0.45, 1.0]
