# Seed 000's sparse-control evaluation as a sweep: grasp success of the simulated user with each
# embedder x to_pose mapping, 10 simulated users each (80 runs of the quickstart: the DLR/HIT
# hand power-grasps the bottle and precision-grasps the eraser).
#   sparsectl sweep configs/sweeps/grasp_embedders_users.yaml --dry-run
#   sparsectl sweep configs/sweeps/grasp_embedders_users.yaml            # all cores of this machine
# A simulated user is a run seed: the user's noise and the synthetic training data's noise both
# derive from it (benchmarks/sparse_control.py keeps the data of seed 0 and varies the user only).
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
