# ETH/UCY leave-one-out sized for this machine (2 CPU cores); choose the held-out scene with
# data.dataset=ethucy:<scene>. Each training split has ~25-30k pedestrian-windows (stride-1
# windows overlap heavily), 3-4x SDD's, so a few epochs go a long way; batches of 32 scenes
# (~300 agents) give enough optimiser steps per epoch. Not in the paper.
data:
  dataset: ethucy:eth
model:
  codebook: low_rank
  rank: 8
  scale: 2.0
train:
  epochs: 16
  batch_size: 32
  lr: 0.001
  rotation_deg: 180.0
  val_every: 2
  threads: 1
  out_dir: runs/ethucy-fast
prior:
  layers: 1
  epochs: 10
  batch_size: 32
  lr: 0.001
  val_every: 2
  sample_steps: 10
