# The AUBO-i5-style arm (seed 004) with its gripper over a table of seed 004's four objects, a red
# target and obstacles at seeded random poses (change `seed` for another layout). For viewing the
# model and for planners' benchmarks.
#   sparsectl run configs/robots_aubo_random_scene.yaml
name: robots_aubo_random_scene
seed: 3
loop:
  rate_hz: 50
  duration_s: 2.0
  realtime: false
robot:
  type: aubo-i5
  force_limit: 10.0
  scene:
    random_objects: [carton, drink_can, wooden_block, soft_ball, red_target]
    random_obstacles: 2
record:
  rrd: true
