# Cross-session evaluation of the sEMG decoder on six people (issue 16): the public two-session
# Myo gesture set (../shared/data/emg_uci_gestures_two_sessions, UCI "EMG data for gestures",
# CC BY 4.0; 8 channels at about 1 kHz). Per person: train on session 1, test on session 2.
#   sparsectl emg eval configs/semg_uci_cross_session.yaml --png out/
# The sampling rate comes from the time column (ms); subject and session from the path; the
# class column's 0 (unmarked, between gestures) is left unlabelled. The data stays in
# ../shared/data.
name: semg_uci_cross_session
seed: 0
input:
  type: semg
  source:
    kind: file
    path: ../shared/data/emg_uci_gestures_two_sessions/*/*_raw_data_*.txt
    file_pattern: (?P<subject>\d+)/(?P<session>\d)_raw_data_
    time_column: time
    time_scale: 0.001
    label_column: class
    class_names: {"0": unmarked, "1": rest, "2": fist, "3": wrist_flexion, "4": wrist_extension,
                  "5": radial_deviation, "6": ulnar_deviation, "7": extended_palm}
    classes: {drop: [unmarked]}
  decoder:
    window_ms: 200.0
    increment_ms: 50.0
    # the labels mark the held gesture (class 0 is the movement between): no transition guard
    transient_ms: 0.0
  evaluation:
    train: {session: 1}
    test: {session: 2}
