# NFL with the authors' settings (rank 4, batch 32).
data:
  dataset: nfl
model:
  codebook: low_rank
  rank: 4
  scale: 25.0
train:
  epochs: 700
  batch_size: 32
  rotation_deg: 180.0
  val_every: 10
  out_dir: runs/nfl
prior:
  epochs: 700
  batch_size: 32
  val_every: 10
