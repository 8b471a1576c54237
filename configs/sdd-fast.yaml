# SDD sized for this machine (2 CPU cores): the authors' model, far fewer epochs.
data:
  dataset: sdd
model:
  codebook: low_rank
  rank: 8
  scale: 50.0
train:
  epochs: 60
  batch_size: 256
  lr: 0.001
  rotation_deg: 180.0
  val_every: 5
  out_dir: runs/sdd-fast
prior:
  epochs: 40
  batch_size: 256
  lr: 0.001
  val_every: 5
