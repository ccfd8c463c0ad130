# Sparse control from a real recording: the control space is learned from the Qualisys capture
# of one person grasping a pillow (../shared/data/hand_mocap_pillow_grasp/, 100 Hz, 21 markers;
# change `dataset.path` to use another recording), and the simulated person power-grasps the
# bottle with the DLR/HIT hand. The recording has no motion labels, so the grasp pose is named
# by shape: `most-closed` = the 5 % of frames whose fingertips are closest together.
name: dlr_hand_real_mocap
seed: 0
loop:
  rate_hz: 60
  duration_s: 30.0
dataset:
  type: qualisys-tsv
  path: ../shared/data/hand_mocap_pillow_grasp/recording.tsv
  marker_map: pillow21
  expected_rate_hz: 100
  feature: fingertips
  dropout: interpolate
  max_gap: 20
  resample_hz: 20          # 6000 frames at 100 Hz -> 1200: Isomap's dense geodesics stay small
embedder:
  type: bp-isomap
  n_neighbors: 8
  to_pose_method: barycentric
robot:
  type: dlr-hit-hand
  time_step: 0.008333333333333333  # physics at 120 Hz, as the quickstart's
  record_every: 6
  scene:
    objects:
      - {name: water_bottle, position: [0.3, -0.15]}
input:
  type: simulated-user
grasp:
  type: subspace
  # This recording's hand frame (from the three hand markers) is not the synthetic model's:
  # rough knuckle positions (m) for the per-finger reach calibration, thumb CMC first. They were
  # estimated from the mean fingertips and typical finger lengths; measure them for your data.
  human_knuckles:
    - [0.030, 0.060, -0.030]
    - [0.066, 0.081, -0.005]
    - [0.084, 0.048, -0.010]
    - [0.086, 0.022, -0.015]
  tasks:
    - name: power-bottle
      object: water_bottle
      target: most-closed
      wrist:
        # the synthetic task's grasp point: with the hand's grip (torque by the contact levers,
        # docs/robots.md) this recording's half-closed fingers hold the bottle there for 10 of
        # 10 simulated users (benchmarks/sparse_control.py --config this file)
        grasp_point: [0.14, 0.013, -0.062]
        rpy: [1.5707963, 0.0, 0.0]
        approach: [0.0, 0.0, 0.2]
        approach_s: 1.2
      approach:
        hand: open
        open_joints: {thumb_opp: 1.5707963}
      success: {min_fingers: 2, min_force_n: 5.0, grip_s: 0.3}
record:
  rrd: true
