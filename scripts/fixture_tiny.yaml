# A tiny demo fixture for the cluster and reproducibility checks (docs/CLUSTER.md,
# docs/REPRODUCIBILITY.md): 3 patterns, 4 read sentences + the rest trials, no video, a random
# search bounded by iterations (a time budget would make the seed model depend on the
# machine's speed).
demo:
  enabled: true
  folder: raw/demo
  video: false
  patterns: [p-a, t-i, k-u]
  corpus: mixed
  utterances: 4
fit:
  starts: 2
  random_search_seconds: 3600
  random_search_iterations: 300
