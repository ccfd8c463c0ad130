# Seed 003's pipeline end to end (issue 10): stereo localisation of the red object, the motion
# QP reach, the sEMG grasp decision (synthetic source), the optimised grasp, hold.
#   sparsectl run configs/semg_stereo_bionic_arm.yaml
# A Bumblebee2-like stereo pair (baseline 12 cm, block matching with 15 px SAD windows) looks at
# the table; the red bottle is segmented in L*a*b* in both images and triangulated from its
# centroids' disparity (D = T f / d), then shifted by the calibrated marker-to-palm offset (seed
# 003 tracks a marker at a known place on the object; the offset takes it to where the palm
# goes). The position is stored from the first frame, before the hand moves in and occludes it.
# The hybrid-motion-force planner (issue 9) reaches that point with the joint-limited motion QP,
# closes the hand on the decoder's "power" decision, optimises the contact forces and lifts.
# Success: metrics.json -> robot.grasp.success and grasp.* (held 5 s).
name: semg_stereo_bionic_arm
seed: 0
loop:
  rate_hz: 20          # the seed's 50 ms control period
  duration_s: 25.0
  realtime: false
input:
  type: semg
  source:
    kind: synthetic
  decoder:              # seed 003's decoder (Hudgins + AdaBoost-SVM), kept
    classifier: adaboost-svm
    features: [mav, wl, zc, ssc]
robot:
  type: bionic-arm
  monitor: red_bottle
  scene:
    catalogue: configs/semg_stereo_bionic_arm.objects.yaml
    objects:
      - name: red_bottle
        position: [-0.05, 0.10]
  initial_joints:      # the pre-grasp of configs/optim_bionic_arm_grasp.yaml
    shoulder_abd: -0.317
    shoulder_flex: 0.0187
    elbow: 1.5379
    wrist_pron: -1.8823
    wrist_flex: -1.575
perception:
  type: stereo
  rate_hz: 4
  camera: {position: [0.45, 0.35, 1.35], target: [-0.05, 0.1, 0.82], width: 320, height: 240}
  baseline: 0.12
  method: bm
  block: 15
  name: red_bottle
  target: red_bottle
  locate: blob-disparity   # the red object matched as one feature in both images: d = x_l - x_r
  texture: [table]         # pattern on the table for the dense disparity; the object stays pure red
  settle_frames: 1   # the initial coordinates are stored (seed 003), before the hand moves in
  offset: [-0.0389, -0.0365, 0.0247]  # palm target (-0.09, 0.065, 0.86) minus the located point
grasp:                 # the parameters of configs/optim_bionic_arm_grasp.yaml (issue 9)
  type: hybrid-motion-force
  object_name: red_bottle        # its stereo estimate is the palm target (no fixed target)
  reach_tolerance: 0.005
  max_task_speed: 0.03
  drift_gain: 3.0
  joint_weights: [100.0, 1.0, 1.0, 100.0, 100.0]
  preshape: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  close_targets: [1.0, 0.977, 1.152, 1.152, 1.152, 1.152]
  close_speed: 20.0
  close_timeout: 2.0
  contacts_needed: 5
  mass: 0.5
  mu: 0.8
  force_solver: socp
  finger_stiffness: 0.2
  lift_height: 0.08
  hold_time: 5.0
record:
  rrd: true
