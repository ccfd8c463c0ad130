# Held-out evaluation of the sEMG decoder on seeded synthetic data (issue 7):
#   sparsectl emg eval configs/semg_synthetic_eval.yaml --classifiers adaboost-svm,svm,lda --window-ms 64,200
# One session of seed 003's protocol (4 repetitions of close/open/pinch, 7 s holds, 5 s rests,
# 4 channels at 1 kHz); repetitions 0-2 train, repetition 3 is held out.
name: semg_synthetic_eval
seed: 0
input:
  type: semg
  train_source:
    kind: synthetic
    repetitions: 4
  decoder:
    window_ms: 64.0
    increment_ms: 16.0
    classifier: adaboost-svm
    features: [mav, wl, zc, ssc]   # seed 003's decoder (Hudgins + AdaBoost-SVM), kept
  evaluation:
    by: repetition
    test: [3]
