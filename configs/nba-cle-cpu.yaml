# nba-cle (the small real NBA set of 14 Cleveland games; NOT LED's benchmark) with the CPU recipe
# of configs/sdd-cpu.yaml (chosen by the SDD recipe study on its validation split,
# docs/RECIPE_STUDY.md): the model of nba-cle-fast.yaml (the authors' NBA model, rank 8),
# trained with batches of 32 scenes (2x the optimiser steps per epoch) for 3x its epochs (120; 60 before the 120-epoch run was chosen on validation),
# warm-up + cosine lr, an EMA of the weights (with warm-up: about 2,900 optimiser steps),
# k-means codebook initialisation and dead-codeword re-seeding, and the authors' schedules
# (lambda_xi held at 0 for 30%, L2 loss, VQ-weight ramp); stage 2 with cosine lr and no EMA
# (as configs/nfl-cpu.yaml). About 40 + 7 CPU-minutes (5,280 + 660 optimiser steps).
data:
  dataset: nba-cle
model:
  codebook: low_rank
  rank: 8
  scale: 5.0
  codebook_init: kmeans
  reseed_dead: true
  lambda_hold: 0.3
  recon_loss: l2
  vq_warmup: 0.05
train:
  epochs: 120
  batch_size: 32
  lr: 0.001
  schedule: cosine
  warmup: 0.02
  ema: 0.999
  ema_warmup: true
  rotation_deg: 180.0
  val_every: 3
  threads: 1
  out_dir: runs/nba-cle-cpu120
prior:
  layers: 1
  epochs: 30
  batch_size: 64
  lr: 0.001
  lr_schedule: cosine
  warmup: 0.02
  ema: 0.0
  val_every: 3
  sample_steps: 10
