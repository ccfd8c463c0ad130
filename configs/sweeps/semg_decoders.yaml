# Seed 003's sEMG decoders as a sweep: each classifier x window length, the decoder trained in
# open() on a synthetic session and decoding another one live in the loop (configs/semg_hand.yaml:
# the hand closes, opens and pinches on the decisions), 5 seeds per point (45 runs).
#   sparsectl sweep configs/sweeps/semg_decoders.yaml
# metrics: online window accuracy against the protocol's cues, and the decision delay from a
# cue to the first decision equal to it (seed 003's budget: 300 ms).
name: semg_decoders
base: ../semg_hand.yaml
set:
  record.rrd: false
grid:
  input.decoder.classifier: [adaboost-svm, svm, lda]
  input.decoder.window_ms: [64, 128, 200]
seeds: 5
resources: {num_cpus: 1}
metrics:
  - input.online_window_accuracy
  - input.decision_delay_s.mean
  - grasp.*
