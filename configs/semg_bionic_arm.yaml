# Seed 003, section IV (issue 7): the sEMG decoder drives the bionic arm's hand, headless.
#   sparsectl run configs/semg_bionic_arm.yaml
# The synthetic source plays seed 003's protocol (5 s rest, 7 s hold: close, open, pinch); the
# AdaBoost-SVM decoder (64 ms windows, 16 ms increments, Hudgins features) is trained in open()
# on another synthetic session and kept in the run folder. Its decisions, mapped to commands
# (close -> power, open -> open, pinch -> precision, relax -> hold), go to the hybrid
# motion/force planner of issue 9: "power" closes the hand on the bottle, "open" releases it.
# metrics.json -> input: decoder facts, online window accuracy, decision delay, compute time;
# -> grasp: the planner's phases.
name: semg_bionic_arm
seed: 0
loop:
  rate_hz: 20              # the seed's 50 ms control period
  duration_s: 45.0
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
  initial_joints:
    shoulder_flex: 0.3
    elbow: 1.2
    wrist_flex: 0.3
  scene:
    objects:
      - name: water_bottle
        position: [-0.20, 0.0]
grasp:
  type: hybrid-motion-force
  object_name: water_bottle
  target: [-0.27, 0.0, 0.88]
  reach_tolerance: 0.015
  grasp_labels: [power]
  release_labels: [open]
  mass: 0.5
  mu: 0.8
  hold_time: 30.0          # hold until the decoder says "open"
  lift_height: 0.08
record:
  rrd: true
