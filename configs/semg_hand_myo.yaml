# The file-source variant of configs/semg_hand.yaml: the real Myo recording (8 channels, 200 Hz,
# ../shared/data/emg_myo_one_subject) is replayed in simulated time. The decoder is trained on
# trials 1-4 and replays trials 5-6 (Hand_Close -> power, Hand_Open -> open, others -> hold).
#   sparsectl run configs/semg_hand_myo.yaml
name: semg_hand_myo
seed: 0
loop:
  rate_hz: 20
  duration_s: 60.0
  realtime: false
input:
  type: semg
  source:
    kind: file
    path: ../shared/data/emg_myo_one_subject
    fs: 200.0
    trials: [5, 6]
  train_source:
    kind: file
    path: ../shared/data/emg_myo_one_subject
    fs: 200.0
    trials: [1, 2, 3, 4]
  decoder:
    window_ms: 200.0
    increment_ms: 16.0
    transient_ms: 0.0
    classifier: adaboost-svm
    features: [mav, wl, zc, ssc]   # seed 003's decoder (Hudgins + AdaBoost-SVM), kept
    vote_n: 8
  emit: every
robot:
  type: dlr-hit-hand
grasp:
  type: posture            # Hand_Close -> power, Hand_Open -> open, the rest -> hold
record:
  rrd: true
