# The training of the shipped gesture model (plugins/inputs/leap/models/gestures-v5.json):
#   sparsectl leap-train ../shared/data/leap_multimodal_users01-12 --config configs/leap_train.yaml \
#       --out plugins/inputs/leap/models/gestures-v5.json
# Recordings: ../shared/data/leap_multimodal_users01-12/user_NN/<split>/<shape>.jsonl.gz; the
# person is the first folder (user_NN), the recorded label the file name (the shape). Which
# shapes are which of seed 004's nine gestures (docs/leap.md) and which are none of them (the
# reject output): the shapes are described in that folder's README.md.
label: file
person: top
classes:
  G1: [index]                       # index pointing
  G2: [fist_moved]                  # fist
  G3: [two]                         # V sign (index + middle)
  G4: [five, palm, palm_m, palm_u]  # open hand: spread, or flat (palm down, on its side, up)
  G5: [up, down]                    # fist with the thumb out (palm up or down)
  G6: [three]                       # index, middle, ring
  G7: [four]                        # four fingers, thumb folded
  G8: [L]                           # thumb + index
  G9: [hang]                        # thumb + little ("call")
  none: [ok, heavy, C]              # ok sign, horns, a C/claw: none of the nine
features: shape
hidden: [32, 32]
alpha: 10.0
max_iter: 200
# Each output weighs the same in the loss: the open hand has four recorded shapes, so four times
# the frames of a sign, and an unweighted fit reads thumb-up fists and unknown shapes as it
# (leave-people-out, docs/leap.md: G5 0.728 -> 0.886, reject-shape events 9 -> 6).
class_weight: balanced
seed: 0
stride: 2
synthetic:
  segments: 120
  offset_segments: 60
  pose_range_deg: 30
  stride: 6
  seed: 0
# When the input emits a gesture (shipped in the model file; gesture_mlp.DecisionRule): the rule
# that the selection of benchmarks/leap.py (training.select_decision: fewest transitions caused
# by reject shapes, then reject >= 0.95, then the best worst gesture) picks from decision_grid
# on all 12 people's held-out predictions (people.with_check.selected_on_all). The nested
# figures in docs/leap.md choose it again per test person from the other 11.
decision:
  smooth_s: 0.0
  hold_s: 0.0
  frames: 5
  min_confidence: 0.85
  reject_margin: 0.0
  skip_tracking_failures: true
  reject_needs_confidence: true
  inert_min_confidence: 0.6
  sure_frames: 2
  sure_confidence: 0.97
# Counted in frames, as seed 004 debounces (n consecutive frames), not in seconds: a hold or a
# smoothing window in seconds delays every change by that long at any frame rate (the 60 Hz
# synthetic stream's accuracy fell from 0.993 to 0.46 with 0.3 s + 0.5 s), while on the shared
# recordings, sampled at about 8 frames/s, n frames already span n/8 s. No confidence floor
# above 0.85: this network's L2 penalty keeps its top probabilities near 0.93-0.97, and at 0.95
# 72% of a live synthetic pointing hand's frames are unsure, so G1 is not accepted in 1.5 s.
# The reject output needs the floor too (v4): when it was a candidate at any probability, a
# hand the network was unsure of was soon reported as none, and the gesture lost (nested
# leave-people-out: G2 0.858 -> 0.949, G7 0.874 -> 0.919, still no reject-caused transition).
# G5..G9, which no state acts on, need 0.6 (v4): a wrong one changes nothing (G5 -> 0.900).
# A run of 2 frames at 0.97 or more is accepted at once (v5): 5 frames are the evidence an
# unclear hand needs, not a clear one, and each start of a gesture cost every person 3 of its
# frames (nested: G1 0.885 -> 0.903, G3 0.895 -> 0.910, G5 0.900 -> 0.914, with no
# reject-caused transition; with the networks of seeds 1-4 it added none either). The reject
# output a candidate when unsure (reject_needs_confidence: false) is no longer in the grid:
# every fold of v4's selection left it out, and the one fold of the larger grid that took it
# read a fist as none (user_02's, 0.98 -> 0.12).
decision_grid:
  smooth_s: [0.0]
  hold_s: [0.0]
  frames: [3, 4, 5, 6]
  min_confidence: [0.7, 0.85]
  reject_margin: [0.0, 0.3]
  reject_needs_confidence: [true]
  inert_min_confidence: [null, 0.6, 0.7]
  sure: [[0, 1.0], [2, 0.97], [2, 0.98], [2, 0.99]]
