# NBA (LED's benchmark layout) with the authors' settings. Use data.dataset=nba-cle for the
# small real Cleveland set that is present (its numbers are not comparable to LED's tables).
data:
  dataset: nba
model:
  codebook: low_rank
  rank: 8
  scale: 5.0
train:
  epochs: 700
  batch_size: 64
  rotation_deg: 180.0
  val_every: 10
  out_dir: runs/nba
prior:
  epochs: 1000
  batch_size: 64
  val_every: 10
