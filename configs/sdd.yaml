# SDD (TrajNet split) with the authors' settings (METHOD.md). 7000 + 3000 epochs is far beyond
# this 2-core machine; configs/sdd-fast.yaml is the budget that fits a session here.
data:
  dataset: sdd
model:
  d_model: 64
  heads: 8
  mlp_dim: 128
  dropout: 0.01
  layers: 1
  codebook: low_rank
  codebook_size: 16
  code_dim: 8
  rank: 8
  scale: 50.0
train:
  epochs: 7000
  batch_size: 256
  lr: 0.0005
  rotation_deg: 180.0
  val_every: 50
  out_dir: runs/sdd
prior:
  epochs: 3000
  batch_size: 256
  rotation_deg: 5.0
  val_every: 50
