# The small real NBA set (14 Cleveland games; NOT LED's benchmark, numbers not comparable with
# published NBA tables), sized for this machine: the authors' NBA model, 40 + 30 epochs.
data:
  dataset: nba-cle
model:
  codebook: low_rank
  rank: 8
  scale: 5.0
train:
  epochs: 40
  batch_size: 64
  lr: 0.001
  rotation_deg: 180.0
  val_every: 2
  threads: 1
  out_dir: runs/nba-cle-fast
prior:
  layers: 1
  epochs: 30
  batch_size: 64
  lr: 0.001
  val_every: 2
  sample_steps: 10
