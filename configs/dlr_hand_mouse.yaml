# Seed 000's experiment with a person at the mouse: the Tk window shows the BP-Isomap control
# space of the synthetic rss2007 hand data (dots coloured by motion, the cursor, the robot's
# pose projected back, the task and grasp phase), the PyBullet GUI shows the DLR/HIT hand, and
# the loop runs in real time at 60 Hz. Move the mouse to shape the hand (the planner places the
# wrist); the status line says which pose to aim for. Space freezes the cursor, r resets it.
# Needs a display. `grasp.mode: click` gives the seed's click-to-set-target interface.
name: dlr_hand_mouse
seed: 0
loop:
  rate_hz: 60
  duration_s: 300.0
  realtime: true
dataset:
  type: synthetic-hand
  preset: rss2007
embedder:
  type: bp-isomap
  n_neighbors: 8
  to_pose_method: barycentric
robot:
  type: dlr-hit-hand
  gui: true
  record_every: 6
  scene:
    objects:
      - {name: water_bottle, position: [0.3, -0.15]}
      - {name: eraser, position: [0.3, 0.15], yaw: 1.5707963, stand: side}
input:
  type: mouse
grasp:
  type: subspace
  mode: continuous
  tasks:   # a person needs more time than the simulated user
    - name: power-bottle
      object: water_bottle
      target: power/hold
      wrist:
        grasp_point: [0.14, 0.013, -0.062]
        rpy: [1.5707963, 0.0, 0.0]
        approach: [0.0, 0.0, 0.2]
        approach_s: 1.2
      approach: {hand: open, open_joints: {thumb_opp: 1.5707963}}
      success: {min_fingers: 2, min_force_n: 5.0, grip_s: 0.3}
      timeout_s: 90
    - name: precision-eraser
      object: eraser
      preshape: precision-index/approach
      target: precision-index/hold
      wrist: {grasp_point: pinch, approach: [0.0, 0.0, 0.08]}
      success: {fingers: [thumb, index], min_fingers: 2, min_force_n: 1.0}
      squeeze_rad: 0.0
      pinch: true           # thumb and index close on the hand's pinch line
      timeout_s: 90
record:
  rrd: true
