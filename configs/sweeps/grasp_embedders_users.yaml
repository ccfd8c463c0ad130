# Seed 000's sparse-control evaluation as a sweep: grasp success of the simulated user with each
# embedder x to_pose mapping, 10 simulated users each (80 runs of the quickstart: the DLR/HIT
# hand power-grasps the bottle and precision-grasps the eraser).
#   sparsectl sweep configs/sweeps/grasp_embedders_users.yaml --dry-run
#   sparsectl sweep configs/sweeps/grasp_embedders_users.yaml            # all cores of this machine
# benchmarks/sparse_control.py's table (success rate and time to grasp per task, path length)
# as runs: the same embedders (k = 8), mappings, 10 users, hand, scene, physics, loop and user.
# A simulated user is a run seed, and a run draws everything from it: the user's noise and also
# the synthetic training data (sparse_control.py keeps the data of seed 0 for every user and
# seeds the user, hand and planner with default_rng(seed), not the run's slot generators), so
# the users differ from the benchmark's ones: success rates and times compare, per-user
# outcomes do not (docs/sweeps.md). The benchmark's smoothness figures are not run metrics.
name: grasp_embedders_users
base: ../quickstart.yaml
set:
  record.rrd: false          # 80 runs: keep the folders small; drop this line for recordings
grid:
  embedder:                  # whole sections, labelled (the label is the results column)
    pca: {type: pca}
    isomap: {type: isomap, n_neighbors: 8}
    windowed-isomap: {type: windowed-isomap, n_neighbors: 8}
    bp-isomap: {type: bp-isomap, n_neighbors: 8}
  embedder.to_pose_method: [nearest, barycentric]
seeds: 10
resources: {num_cpus: 1}     # PyBullet runs on one thread
metrics:
  - grasp.success_rate
  - grasp.tasks.*.success
  - grasp.tasks.*.time_to_grasp_s
