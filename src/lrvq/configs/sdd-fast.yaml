# SDD sized for this machine (2 CPU cores): the authors' model (d=64, 1 layer, 8 heads,
# C=16, D_r=8, rank 8, batch 256 scenes), far fewer epochs than their 7000 + 3000.
# Stage 1 takes about 10-15 min, stage 2 about 10 min on this machine.
data:
  dataset: sdd
model:
  codebook: low_rank
  rank: 8
  scale: 50.0
train:
  epochs: 150
  batch_size: 256
  lr: 0.001
  rotation_deg: 180.0
  val_every: 5
  threads: 1
  out_dir: runs/sdd-fast
prior:
  layers: 1
  epochs: 100
  batch_size: 256
  lr: 0.001
  val_every: 5
  sample_steps: 10
