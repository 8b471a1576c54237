# NFL with the CPU recipe of configs/sdd-cpu.yaml (chosen by the SDD recipe study on its
# validation split, docs/study/RECIPE_STUDY.md): the authors' model of nfl-fast.yaml (rank 4),
# trained with batches of 16 plays (2x nfl-fast's optimiser steps per epoch) for 6x its epochs,
# warm-up + cosine lr, an EMA of the weights, k-means codebook initialisation and dead-codeword
# re-seeding, and the authors' schedules (lambda_xi held at 0 for 30%, L2 loss, VQ-weight
# ramp); stage 2 with cosine lr and no EMA. The shipped `nfl` model: 240 epochs of stage 1
# (88 CPU-minutes measured, partly on a shared machine; 80 epochs took 25 and validated
# 0.64 m reconstruction against 0.42, 1.29/2.32 m ADE20/FDE20 at 3.2 s against 1.11/1.99) + 90 of
# stage 2 (18.2 CPU-minutes; trained on that stage 1 taken out of the file with `lrvq export nfl
# s1.safetensors --stage vqvae --float32`; 30 epochs, 6.6 CPU-minutes, validated 1.024/1.825 m at
# 20 steps against 0.987/1.795, docs/study/RECIPE_STUDY.md). 20 reverse steps, chosen on the whole
# validation split (docs/study/BENCHMARKS.md). The shipped nfl's stage 1 then trained 120 epochs more from
# those weights: `lrvq train vqvae --init nfl --config configs/nfl-cpu.yaml train.epochs=120
# train.lr=3e-4` (37.7 CPU-minutes), with a 90-epoch stage 2 on it (docs/study/RECIPE_STUDY.md), then 200
# more: `lrvq train vqvae --init nfl --config configs/nfl-cpu.yaml train.epochs=200 train.lr=1e-3`
# (76.1 CPU-minutes), again with a 90-epoch stage 2: the shipped nfl.
# Stage 2 at 30 epochs had about 870 optimiser steps: an EMA of 0.999 (time constant 1,000 steps) validated
# weights still ~40% at their initialisation and lost on validation (docs/study/RECIPE_STUDY.md); for an
# EMA on so short a run, use prior.ema_warmup: true.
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
  epochs: 240
  batch_size: 16
  lr: 0.001
  schedule: cosine
  warmup: 0.02
  ema: 0.999
  rotation_deg: 180.0
  val_every: 4
  threads: 1
  out_dir: runs/nfl-cpu240
prior:
  layers: 1
  epochs: 90
  batch_size: 32
  lr: 0.001
  lr_schedule: cosine
  warmup: 0.02
  ema: 0.0
  val_every: 3
  sample_steps: 20
