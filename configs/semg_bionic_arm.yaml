# Seed 003, section IV (issue 7): the sEMG decoder drives the bionic arm's hand, headless.
#   sparsectl run configs/semg_bionic_arm.yaml
# The synthetic source plays seed 003's protocol (5 s rest, 7 s hold: close, open, pinch); the
# AdaBoost-SVM decoder (64 ms windows, 16 ms increments, Hudgins features) is trained in open()
# on another synthetic session and kept in the run folder. Its decisions, mapped to commands
# (close -> power, open -> open, pinch -> precision, relax -> hold), go to the hybrid
# motion/force planner of issue 9: "power" closes the hand on the bottle, "open" releases it.
# The scene and the reach are configs/bionic_arm_grasp.yaml's: the bottle where the palm reaches
# it from a pre-grasp 4 cm behind, with nothing touching at reset (issue 18: the old pose, bottle
# at (-0.20, 0) under a level forearm, started with the forearm 57.5 mm inside the bottle, which
# was knocked off the table; the wrist then lay on the table at up to 129 N).
# Outcome: the reach stops at the stand-off, "power" closes the hand on the bottle, and the
# planner refuses the grasp with what would hold it (Table 1's 0.13 N m per finger cannot hold
# the 0.5 kg bottle; docs/optimisation.md), every phalanx within its limit (docs/semg.md).
# metrics.json -> input: decoder facts, online window accuracy, decision delay, compute time;
# -> grasp: the planner's phases and the refusal; -> robot: contact peaks per link.
name: semg_bionic_arm
seed: 0
loop:
  rate_hz: 20              # the seed's 50 ms control period
  duration_s: 45.0         # the whole protocol; the run ends earlier when the planner is done
  realtime: false
input:
  type: semg
  source:
    kind: synthetic
    repetitions: 1
  decoder:
    window_ms: 64.0
    increment_ms: 16.0
    classifier: adaboost-svm
    features: [mav, wl, zc, ssc]   # seed 003's decoder (Hudgins + AdaBoost-SVM), kept
    vote_n: 8              # 8 x 16 ms: steadier commands, still inside the 300 ms budget
  emit: every              # the planner reads the current command each tick (it may be busy reaching)
robot:
  type: bionic-arm
  monitor: water_bottle
  scene:
    objects:
      - name: water_bottle     # 0.5 kg, the catalogue's nearest to the seed's 0.51 kg
        position: [-0.05, 0.10]
  initial_joints:      # pre-grasp of configs/bionic_arm_grasp.yaml: palm 4 cm behind its grasp
    shoulder_abd: -0.317   # pose, facing +x, the fingers' flexion axis vertical
    shoulder_flex: 0.0187
    elbow: 1.5379
    wrist_pron: -1.8823
    wrist_flex: -1.575
grasp:
  type: hybrid-motion-force
  object_name: water_bottle
  target: [-0.09, 0.065, 0.86]  # palm centre: the bottle in front of the fingers (world, m)
  reach_tolerance: 0.005
  max_task_speed: 0.03           # slow reach and lift (at 0.1 m/s the bottle slips out)
  drift_gain: 3.0                # the seed's lambda
  # the reach needs only shoulder and elbow flexion; heavy weights on the other joints keep
  # the palm's orientation (the power grasp fails if it turns by ~0.05 rad)
  joint_weights: [100.0, 1.0, 1.0, 100.0, 100.0]
  preshape: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # thumb roll into opposition first (0.5 s)
  close_targets: [1.0, 0.977, 1.152, 1.152, 1.152, 1.152]  # thumb roll, thumb, four fingers
  close_speed: 20.0    # command the closed posture at once: a slow close pushes the bottle away
  close_timeout: 2.0
  contacts_needed: 5
  grasp_labels: [power]
  release_labels: [open]
  mass: 0.5
  force_margin: 1.0    # as bionic_arm_grasp.yaml: the load itself, no margin
  mu: 0.8
  force_solver: socp
  finger_stiffness: 0.2
  lift_height: 0.08
  hold_time: 30.0          # hold until the decoder says "open"
record:
  rrd: true
