# nba-cle (the small real NBA set of 14 Cleveland games; NOT LED's benchmark) with the CPU recipe
# of configs/sdd-cpu.yaml (chosen by the SDD recipe study on its validation split,
# docs/study/RECIPE_STUDY.md): the model of nba-cle-fast.yaml (the authors' NBA model, rank 8),
# trained with batches of 32 scenes (2x the optimiser steps per epoch) for 240 epochs,
# warm-up + cosine lr, an EMA of the weights (with warm-up), k-means codebook initialisation and
# dead-codeword re-seeding, and the authors' schedules (lambda_xi held at 0 for 30%, L2 loss,
# VQ-weight ramp); stage 2 with cosine lr, no EMA, 90 epochs. Validation holds out a whole game
# (val_by: video; the windows overlap, so carving single windows leaks, docs/TRAINING.md,
# "Training"). The stage-1 length (120 -> 240) and stage-2 length (30 -> 90) were chosen on that
# held-out game (docs/study/RECIPE_STUDY.md, nba-cle). About 87 + 18 CPU-minutes (8,880 + 1,710 optimiser
# steps; measured beside other jobs on the 2 cores).
# The shipped `nba-cle` trains this config's stage 1, then 150 epochs more from its weights at the peak lr,
# then a 180-epoch prior with a heavier x0 loss, then that prior 180 epochs more from its weights at the peak lr,
# sampled at temperature 0.8 and reduced by per-agent k-means with time weight 1 (docs/study/RECIPE_STUDY.md, nba-cle,
# decisions 5, 6, 8 and 10; docs/study/BENCHMARKS.md; 48.4 + 38.1 + 34.6 CPU-min):
# lrvq train vqvae --init <its best.safetensors> --config configs/nba-cle-cpu.yaml train.epochs=150 train.lr=1e-3
# lrvq train prior --vqvae <that run's best.safetensors> --config configs/nba-cle-cpu.yaml prior.aux_weight=1.0 prior.epochs=180
# lrvq train prior --vqvae <the same> --init <that prior's best.safetensors> --config configs/nba-cle-cpu.yaml prior.aux_weight=1.0 prior.epochs=180
data:
  dataset: nba-cle
  val_by: video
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
  epochs: 240
  batch_size: 32
  lr: 0.001
  schedule: cosine
  warmup: 0.02
  ema: 0.999
  ema_warmup: true
  rotation_deg: 180.0
  val_every: 3
  threads: 1
  out_dir: runs/nba-cle-video240
prior:
  layers: 1
  epochs: 90
  batch_size: 64
  lr: 0.001
  lr_schedule: cosine
  warmup: 0.02
  ema: 0.0
  val_every: 3
  sample_steps: 10
