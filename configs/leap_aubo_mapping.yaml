# Seed 004, sections 2.1 and 2.3 (issue 8): a Leap-style gesture stream drives the AUBO i5 arm.
#   sparsectl run configs/leap_aubo_mapping.yaml
# The synthetic hand stream (seed 004's jitter, dropped frames) is sent over real loopback UDP by
# the leap input itself, in lock-step with the loop (deterministic), parsed, Kalman-filtered and
# classified (9-gesture MLP, trained on synthetic frames when the input opens). The
# gesture-mapping planner runs seed 004's state machine: the open hand (G4) opens the gripper,
# the fist (G2) enters mapping and the hand's round and reciprocating path moves the arm's tool
# (Eqs. 11-17, Fig. 14), the hand leaving view holds the arm, G3 leaves mapping, G1 points at
# an object and then a target on the table (dwell-confirmed; reported, for issue 10's planner).
# metrics.json -> input: datagrams, malformed, gesture accuracy, filter error, per-frame time;
#              -> grasp: state transitions, selections, tracking error of the arm against the
#                 scaled hand path (tracking_arm_rms_m), clipped steps, contact force.
name: leap_aubo_mapping
seed: 0
loop:
  rate_hz: 60              # the seed's Leap rate
  duration_s: 32.0
  realtime: false
input:
  type: leap
  source: udp
  send: synthetic
  send_mode: lockstep
  timeout_s: 0.25
  # a scripted synthetic stream of 1 s segments: the decision of the model before v2 (react in
  # 4 frames at >= 0.6, no sooner); the shipped rule (5 frames at >= 0.85 or 2 at >= 0.97, chosen
  # on real hands, docs/leap.md) leaves more of this stream's frames unsure
  debounce_frames: 4
  smooth_s: 0.0
  hold_s: 0.0
  min_confidence: 0.6
  sure_frames: 0
  synthetic:
    rate_hz: 60
    drop_prob: 0.02
    transition_s: 0.25
    script:
      - {gesture: G21, duration_s: 0.5}
      - {gesture: G4, duration_s: 1.0}
      - {gesture: G2, duration_s: 1.0}
      - {gesture: G2, duration_s: 8.0, motion: circle, radius_mm: 40, period_s: 4.0, yaw_rate_dps: 5}
      - {gesture: G2, duration_s: 4.0, motion: line, radius_mm: 30, period_s: 2.0}
      - {gesture: G21, duration_s: 1.0}
      - {gesture: G2, duration_s: 4.0, motion: circle, radius_mm: 30, period_s: 4.0}
      - {gesture: G3, duration_s: 1.0}
      - {gesture: G1, duration_s: 2.5, pitch_deg: -30}
      - {gesture: G5, duration_s: 0.8}
      - {gesture: G1, duration_s: 2.5, pitch_deg: -30, offset_mm: [120, 0, 0]}
      - {gesture: G6, duration_s: 0.8}
      - {gesture: G4, duration_s: 1.5}
robot:
  type: aubo-i5
grasp:
  type: gesture-mapping
  k: 1.0
  rotation: yaw
  dwell_s: 1.0
  dwell_radius: 0.03
  limits:
    workspace_min: [-0.3, -0.5, 0.78]
    workspace_max: [0.55, 0.5, 1.3]
    max_speed: 0.5
    max_angular_speed: 1.5
  force_limit_n: 10.0
record:
  rrd: true
