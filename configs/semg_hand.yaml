# Seed 003, section IV (issue 7): surface EMG decides closing, opening and pinching of the
# 13-DOF DLR/HIT-style hand, headless.
#   sparsectl run configs/semg_hand.yaml
# The synthetic source plays seed 003's protocol (5 s rest, 7 s hold: close, open, pinch) on the
# seed's four forearm muscles; the AdaBoost-SVM decoder (64 ms windows, 16 ms increments, Hudgins
# features) is trained in open() on another synthetic session (or `sparsectl fit` first). Its
# decisions become commands (close -> power, open -> open, pinch -> precision, relax -> hold)
# and the `posture` planner drives the hand to each posture.
# metrics.json -> input: decoder facts, online window accuracy, decision delay;
#              -> grasp: postures commanded / reached and the time each took.
# The bionic arm variant (grasping a bottle with optimised forces) is configs/semg_bionic_arm.yaml.
name: semg_hand
seed: 0
loop:
  rate_hz: 50
  duration_s: 40.0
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
robot:
  type: dlr-hit-hand
grasp:
  type: posture            # default postures: open, power, precision of the DLR/HIT hand
record:
  rrd: true
