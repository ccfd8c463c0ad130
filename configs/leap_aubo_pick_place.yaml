# Seed 004's gesture-driven pick and place (its Fig. 10b), end to end and headless (issue 10).
#   sparsectl run configs/leap_aubo_pick_place.yaml
# A synthetic right hand (seed 004's jitter, dropped frames) is sent over loopback UDP by the leap
# input in lock-step with the loop, filtered and classified. The person points at the box (G1,
# 1 s dwell), then at the target spot; the rgbd camera finds the objects on the table and the
# gesture-pick-place planner takes the box perceived nearest the pointed spot: PRM to 10 cm
# above it (the obstacle and the can are perceived boxes), straight descent, gripper closes
# (10 N), lift, PRM to 10 cm above the target with the box attached to the tool. The fist (G2)
# enters mapping: the hand goes down 21 cm, mapped at k = 0.5 onto the tool (the seed's small
# final motion), the open hand (G4) releases, the arm retreats and the run ends.
# The G1 palm offsets aim the noise-free hand at (0.30, -0.15) and (0.30, 0.17):
#   python -c "from sparsectl.plugins.grasp.gestures.pick_place import pointing_offset as p; print(p((0.3, -0.15)), p((0.3, 0.17)))"
# (the stream's per-segment finger-angle noise moves the indicated spots by a few cm; success is
# judged against the indicated target).
# metrics.json -> grasp.outcome: success (object within 2 cm of the target, upright, released),
#   grasp.autonomous_fraction (share of the tool's path the robot did by itself), the plans,
#   the phases and the FSM transitions; perception: per-frame times and position errors.
name: leap_aubo_pick_place
seed: 0
loop:
  rate_hz: 60
  duration_s: 42.0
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
      - {gesture: G8, duration_s: 1.5}
      - {gesture: G1, duration_s: 2.5, pitch_deg: -30, offset_mm: [-90.3, 0, -25.0]}
      - {gesture: G8, duration_s: 0.8}
      - {gesture: G1, duration_s: 2.5, pitch_deg: -30, offset_mm: [229.7, 0, -25.0]}
      - {gesture: G8, duration_s: 18.0}
      - {gesture: G2, duration_s: 1.0}
      # the fist goes down 21 cm in 1 cm steps (the stream holds a palm offset per segment)
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -10, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -20, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -30, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -40, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -50, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -60, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -70, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -80, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -90, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -100, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -110, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -120, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -130, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -140, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -150, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -160, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -170, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -180, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -190, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -200, 0]}
      - {gesture: G2, duration_s: 0.15, offset_mm: [0, -210, 0]}
      - {gesture: G2, duration_s: 1.0, offset_mm: [0, -210, 0]}
      - {gesture: G4, duration_s: 2.0, offset_mm: [0, -210, 0]}
      - {gesture: G8, duration_s: 8.0, offset_mm: [0, -210, 0]}
robot:
  type: aubo-i5
  monitor: carton
  scene:
    objects:
      - {name: carton, position: [0.30, -0.15], yaw: 0.3}
      - {name: obstacle, position: [0.30, 0.02]}
      - {name: drink_can, position: [0.05, 0.30]}
perception:
  type: rgbd
  rate_hz: 2
  record_images: true
grasp:
  type: gesture-pick-place
  k: 0.5
  rotation: yaw
  dwell_s: 1.0
  dwell_radius: 0.03
  limits:
    workspace_min: [-0.3, -0.5, 0.74]
    workspace_max: [0.55, 0.5, 1.3]
    max_speed: 0.5
    max_angular_speed: 1.0
  force_limit_n: 10.0
  intended_target: [0.30, 0.17]
record:
  rrd: true
