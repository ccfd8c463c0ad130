# Held-out evaluation of the sEMG decoder on the real Myo recording (seed 003, IV; issue 7):
#   sparsectl emg eval configs/semg_myo_eval.yaml --classifiers adaboost-svm,svm,lda --window-ms 64,200
# Train on trials 1-4, test on trials 5-6, all five classes. The data stays in ../shared/data.
name: semg_myo_eval
seed: 0
input:
  type: semg
  source:
    kind: file
    path: ../shared/data/emg_myo_one_subject
    fs: 200.0
  decoder:
    window_ms: 200.0
    increment_ms: 16.0
    # each file is one steady 3 s hold: there is no cue change inside a file to guard against
    transient_ms: 0.0
    classifier: adaboost-svm
    features: [mav, wl, zc, ssc]   # seed 003's decoder (Hudgins + AdaBoost-SVM), kept
  evaluation:
    by: trial
    test: [5, 6]
