# NFL with the CPU recipe of configs/sdd-cpu.yaml (chosen by the SDD recipe study on its
# validation split, docs/RECIPE_STUDY.md): the authors' model of nfl-fast.yaml (rank 4),
# trained with batches of 16 plays (2x nfl-fast's optimiser steps per epoch) for 2x its epochs,
# warm-up + cosine lr, an EMA of the weights, k-means codebook initialisation and dead-codeword
# re-seeding, and the authors' schedules (lambda_xi held at 0 for 30%, L2 loss, VQ-weight
# ramp); stage 2 with cosine lr + EMA. About 30 + 8 CPU-minutes.
data:
  dataset: nfl
model:
  codebook: low_rank
  rank: 4
  scale: 25.0
  codebook_init: kmeans
  reseed_dead: true
  lambda_hold: 0.3
  recon_loss: l2
  vq_warmup: 0.05
train:
  epochs: 80
  batch_size: 16
  lr: 0.001
  schedule: cosine
  warmup: 0.02
  ema: 0.999
  rotation_deg: 180.0
  val_every: 4
  threads: 1
  out_dir: runs/nfl-cpu
prior:
  layers: 1
  epochs: 30
  batch_size: 32
  lr: 0.001
  lr_schedule: cosine
  warmup: 0.02
  ema: 0.999
  val_every: 3
  sample_steps: 5
