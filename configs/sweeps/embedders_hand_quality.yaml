# Every embedder on the synthetic rss2007 hand data (fingertips, 12-D, k = 8), 20 seeds: the
# embedding-quality figures each fit reports (seed 000's Table II: consistency and continuity
# errors; trustworthiness and continuity). Each seed draws its own data set, so each run fits.
#   sparsectl sweep configs/sweeps/embedders_hand_quality.yaml
# (seed 000's Table I, the Swiss roll with injected short circuits: table1_swiss_roll.yaml.)
name: embedders_hand_quality
base: ../embedders_bp_isomap_rss2007.yaml
set:
  record.rrd: false
grid:
  embedder:
    pca: {type: pca}
    isomap: {type: isomap, n_neighbors: 8}
    st-isomap: {type: st-isomap, n_neighbors: 8}
    windowed-isomap: {type: windowed-isomap, n_neighbors: 8}
    bp-isomap: {type: bp-isomap, n_neighbors: 8}
    hlle: {type: hlle, n_neighbors: 8}
    mvu: {type: mvu, n_neighbors: 8}
    bp-mvu: {type: bp-mvu, n_neighbors: 8}
seeds: 20
resources: {num_cpus: 1}
metrics:
  - embedder.consistency_error
  - embedder.continuity_error
  - embedder.trustworthiness
  - embedder.continuity
  - fit.fit_s
