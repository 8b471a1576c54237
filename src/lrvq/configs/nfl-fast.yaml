# NFL sized for this machine (2 CPU cores): the authors' model (rank 4, batch 32 plays of
# 23 agents), 40 + 30 epochs instead of 700 + 700. About 10 + 8 minutes on one core.
data:
  dataset: nfl
model:
  codebook: low_rank
  rank: 4
  scale: 25.0
train:
  epochs: 40
  batch_size: 32
  lr: 0.001
  rotation_deg: 180.0
  val_every: 2
  threads: 1
  out_dir: runs/nfl-fast
prior:
  layers: 1
  epochs: 30
  batch_size: 32
  lr: 0.001
  val_every: 2
  sample_steps: 10
