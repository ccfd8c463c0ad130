# Seed 000's Table I as a sweep: every embedder on the noisy Swiss roll (1000 points on the
# sheet, rolled up; its 10-NN graph corrupted by three short circuits), 20 seeds, each error
# against the true geodesic distances (embedder.ground_truth_error: sum over pairs of
# (||y_i - y_j|| - D_ij)^2, D the distances on the sheet) and what BP removed of the short
# circuits. Seed s is the roll and the short circuits of benchmarks/swiss_roll_denoising.py's
# seed s (the swiss-roll data set draws them with the same generator); the graph-based
# embedders fit on the corrupted graph the data set brings, as the benchmark's do.
#   sparsectl sweep configs/sweeps/table1_swiss_roll.yaml
# The axes are zipped (list): each embedder with the roll it runs on, so 'clean-isomap' is Isomap
# on the same roll without short circuits (the benchmark's "Isomap (clean graph)": what
# BP-Isomap should come back to). The seed's table has PCA, FastMVU (mvu), Isomap, BP-FastMVU
# (bp-mvu) and BP-Isomap; HLLE and the temporal Isomaps run too (every embedder), though the
# roll's points have no temporal order for windowed-isomap's and st-isomap's windows.
# BP's message schedule is drawn from each run's seed (the benchmark's uses bp_seed = seed);
# both remove exactly the three short circuits on every seed measured (docs/sweeps.md).
name: table1_swiss_roll
base: ../embedders_bp_isomap_rss2007.yaml
set:
  record.rrd: false
  dataset: {type: swiss-roll}          # 1000 points, 10-NN graph, 3 short circuits
list:
  embedder:
    pca: {type: pca}
    mvu: {type: mvu, n_neighbors: 10}
    isomap: {type: isomap, n_neighbors: 10}
    bp-mvu: {type: bp-mvu, n_neighbors: 10}
    bp-isomap: {type: bp-isomap, n_neighbors: 10}
    clean-isomap: {type: isomap, n_neighbors: 10}
    hlle: {type: hlle, n_neighbors: 10}
    windowed-isomap: {type: windowed-isomap, n_neighbors: 10}
    st-isomap: {type: st-isomap, n_neighbors: 10}
  dataset.short_circuits: [3, 3, 3, 3, 3, 0, 3, 3, 3]
seeds: 20
resources: {num_cpus: 1}
metrics:
  - embedder.ground_truth_error
  - embedder.short_circuits_removed
  - embedder.genuine_edges_removed
  - fit.fit_s
