# Seed 003, section VI (issue 9): the 5-DOF bionic arm reaches the bottle with the joint-limited
# motion QP, the sEMG decoder's "power" decision closes the hand (a power grasp: palm and five
# fingers), the grasp force optimisation runs on the measured contacts with the fingers' rated
# torques, the arm lifts the bottle 8 cm and holds it for 5 s.
#   sparsectl run configs/bionic_arm_grasp.yaml
# Headless. The outcome: metrics.json -> robot.grasp (success: lifted >= 5 cm, then held 2 s
# with < 1 cm slip) and grasp.* (phases, force status, contact forces).
name: bionic_arm_grasp
seed: 0
loop:
  rate_hz: 20          # the seed's 50 ms control period
  duration_s: 25.0
  realtime: false
input:
  type: semg           # synthetic seed-003 protocol: rest 5 s, then the postures are held
  source:
    kind: synthetic
  decoder:
    classifier: adaboost-svm
    features: [mav, wl, zc, ssc]   # seed 003's decoder (Hudgins + AdaBoost-SVM), kept
robot:
  type: bionic-arm
  monitor: water_bottle
  scene:
    objects:
      - name: water_bottle     # 0.5 kg, the catalogue's nearest to the seed's 0.51 kg
        position: [-0.05, 0.10]
  initial_joints:      # pre-grasp: palm 4 cm behind its grasp pose, facing +x, finger flexion
    shoulder_abd: -0.317   # axis vertical (found by least squares on the robot's kinematics)
    shoulder_flex: 0.0187
    elbow: 1.5379
    wrist_pron: -1.8823
    wrist_flex: -1.575
grasp:
  type: hybrid-motion-force
  object_name: water_bottle
  target: [-0.09, 0.065, 0.86]  # palm centre: the bottle in front of the fingers (world, m)
  reach_tolerance: 0.005
  max_task_speed: 0.03           # slow reach and lift (at 0.1 m/s the bottle slips out)
  drift_gain: 3.0                # the seed's lambda
  # the reach from the pre-grasp needs only shoulder and elbow flexion; heavy weights on the
  # other joints keep the palm's orientation (this power grasp fails if it turns by ~0.05 rad)
  joint_weights: [100.0, 1.0, 1.0, 100.0, 100.0]
  preshape: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # thumb roll into opposition first (0.5 s)
  close_targets: [1.0, 0.977, 1.152, 1.152, 1.152, 1.152]  # thumb roll, thumb, four fingers
  close_speed: 20.0    # command the closed posture at once: a slow close pushes the bottle away
  close_timeout: 2.0
  contacts_needed: 5
  mass: 0.5
  force_margin: 1.0    # with 1.5 no contact snapshot is feasible under the rated 0.13 N m
  mu: 0.8
  force_solver: socp
  finger_stiffness: 0.2
  lift_height: 0.08
  hold_time: 5.0
record:
  rrd: true
