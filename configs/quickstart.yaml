# The main demo (`make demo`): seed 000's experiment, headless. A simulated person steers a
# cursor in a 2-D control space learned by BP-Isomap (k = 8, barycentric to_pose) from the
# synthetic rss2007 hand data, and the 13-DOF DLR/HIT hand (1) power-grasps the water bottle and
# (2) precision-grasps the eraser. Prints a per-task summary table and the recording to open.
name: quickstart
seed: 0
loop:
  rate_hz: 60
  duration_s: 40.0      # an upper bound: the run ends when both tasks are over
  realtime: false
dataset:
  type: synthetic-hand
  preset: rss2007
embedder:
  type: bp-isomap
  n_neighbors: 8
  to_pose_method: barycentric
robot:
  type: dlr-hit-hand
  time_step: 0.008333333333333333  # physics at 120 Hz, 2 steps per tick, half the physics
                                   # cost; both grasps held for 10 of 10 simulated users, no
                                   # finger link above 10 N (docs/robots.md, the grip)
  record_every: 6       # log the 3-D hand and its joints at 10 Hz
  scene:
    objects:
      - {name: water_bottle, position: [0.3, -0.15]}
      - {name: eraser, position: [0.3, 0.15], yaw: 1.5707963, stand: side}
input:
  type: simulated-user
  throughput: 12.0      # bits/s, the seeds' 10-15 bits/s for neural decoding
grasp:
  type: subspace        # default tasks: power-bottle, precision-eraser
record:
  rrd: true
