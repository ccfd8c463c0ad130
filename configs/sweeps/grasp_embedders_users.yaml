# Seed 000's sparse-control evaluation as a sweep: grasp success of the simulated user with each
# embedder x to_pose mapping, 10 simulated users each (80 runs of the quickstart: the DLR/HIT
# hand power-grasps the bottle and precision-grasps the eraser).
#   sparsectl sweep configs/sweeps/grasp_embedders_users.yaml --dry-run
#   sparsectl sweep configs/sweeps/grasp_embedders_users.yaml            # all cores of this machine
# benchmarks/sparse_control.py runs this file's runs (narrowed by its --embedders, --mappings,
# --seeds) through the sweep engine with a runner of its own: the training data drawn once from
# the base's seed (0) for every user, each embedder fitted once, the user, hand and planner
# seeded with default_rng(seed); its success rates, times to grasp and path lengths come from
# that sweep's results table. `sparsectl sweep` of this file runs ordinary runs instead: a run
# draws everything from its seed, the synthetic training data too, and each slot from its own
# generator, so its users differ from the benchmark's: success rates and times compare,
# per-user outcomes do not (docs/sweeps.md). The smoothness figures are not run metrics.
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
