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
  # The retargeting's human hand is calibrated from this recording's markers (human_hand:
  # auto): the hand frame turned onto the open fingers and their flexion axis, the knuckles
  # fitted from the proximal-phalanx markers over all frames, the finger lengths from the
  # tips (docs/sparse-control.md "The recording's hand"). human_knuckles would override it.
  tasks:
    - name: power-bottle
      object: water_bottle
      target: most-closed
      wrist:
        # the synthetic task's grasp point (benchmarks/sparse_control.py --config this file)
        grasp_point: [0.14, 0.013, -0.062]
        rpy: [1.5707963, 0.0, 0.0]
        approach: [0.0, 0.0, 0.2]
        approach_s: 1.2
      approach:
        hand: open
        open_joints: {thumb_opp: 1.5707963}
      # 3 N, not the synthetic task's 5 N: this person's most-closed pose keeps the fingers
      # straight (the flexion is at the knuckles), so before the grip reflex only the proximal
      # links press, 4-5 N in all (docs/sparse-control.md)
      success: {min_fingers: 2, min_force_n: 3.0, grip_s: 0.3}
record:
  rrd: true
